"""Reductions over short trailing axes, for the hot loops of the batched rollout.

Why: numpy's ``ufunc.reduce`` over an axis of length 3 (a vector's components) or 8 (an arm's
bodies) costs ~10-40 µs per call on a few hundred rows, 5-10 times the elementwise operations
it replaces. These helpers give the same results (max, min and logical reductions are exact)
with a few elementwise operations or one boolean matrix product.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def max3(a: FloatArray) -> FloatArray:
    """``a.max(axis=-1)`` for a last axis of length 3."""
    return np.maximum(np.maximum(a[..., 0], a[..., 1]), a[..., 2])


def min3(a: FloatArray) -> FloatArray:
    """``a.min(axis=-1)`` for a last axis of length 3."""
    return np.minimum(np.minimum(a[..., 0], a[..., 1]), a[..., 2])


def any3(a: BoolArray) -> BoolArray:
    """``a.any(axis=-1)`` for a last axis of length 3."""
    return a[..., 0] | a[..., 1] | a[..., 2]


def sum_sq3(a: FloatArray) -> FloatArray:
    """Squared norms over a last axis of length 3, summed x, y, z in order."""
    return a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1] + a[..., 2] * a[..., 2]


def any_rows(a: BoolArray) -> BoolArray:
    """``a.any(axis=tuple(range(1, a.ndim)))``: whether each row has a ``True``."""
    width = math.prod(a.shape[1:])
    if width == 0 or len(a) == 0:
        return np.zeros(len(a), dtype=bool)
    flat = a.reshape(len(a), width)
    return np.asarray(flat @ np.ones(flat.shape[1], dtype=bool), dtype=bool)


def all_rows(a: BoolArray) -> BoolArray:
    """``a.all(axis=1)`` for a 2-D boolean array."""
    return ~any_rows(~a)


def some(a: BoolArray) -> bool:
    """``a.any()`` without the method's Python-level overhead."""
    return bool(np.count_nonzero(a))


__all__ = ["all_rows", "any3", "any_rows", "max3", "min3", "some", "sum_sq3"]
