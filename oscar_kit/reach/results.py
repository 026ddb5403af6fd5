"""What a batch of reach trials ends with, and the score: each defined once.

The score of a trial is the fraction of the start distance covered,
``(d_start - d_final) / d_start`` (paper §5.1), 0 when the hand starts on the target.
:func:`trial_scores` computes it for every trial of a batch, one 3-vector norm per trial (so a
trial's distances do not depend on the batch it is in); every result of the toolkit, from one
:class:`~oscar_kit.reach.episode.Episode` to a back-end's :class:`BatchResult`, takes it from
there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument
from oscar_kit.reach.rules import OUTCOMES, Outcome

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


#: A selection of trials: integer positions, a boolean mask or a slice.
Index = slice | npt.ArrayLike


def positions(indices: Index, n: int) -> IntArray:
    """Integer positions of a selection of ``n`` items."""
    if isinstance(indices, slice):
        return np.arange(n)[indices]
    arr = np.asarray(indices)
    if arr.dtype == np.bool_:
        if arr.shape != (n,):
            raise InvalidArgument(f"a boolean selection must have shape ({n},), got {arr.shape}")
        return np.flatnonzero(arr)
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise InvalidArgument(f"indices must be integers, a boolean mask or a slice, got {arr!r}")
    return np.arange(n)[arr.astype(np.int64).reshape(-1)]


def readonly(a: npt.NDArray[np.generic]) -> npt.NDArray[np.generic]:
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class BatchResult:
    """The end of B trials, in trial order.

    Attributes:
        outcome: Index into :data:`~oscar_kit.reach.rules.OUTCOMES` (``"stopped"``, ``"illegal"``,
            ``"collision"``, ``"max_moves"``), shape (B,).
        score: ``(d_start - d_final) / d_start`` (0 when the hand starts on the target), (B,).
        final_distance_cm: Hand-to-target distance at the end [cm], (B,).
        start_distance_cm: Hand-to-target distance at the start [cm], (B,).
        moves: Moves made, (B,).
        final_q: The last legal configuration [rad], (B, nq).
    """

    outcome: IntArray
    score: FloatArray
    final_distance_cm: FloatArray
    start_distance_cm: FloatArray
    moves: IntArray
    final_q: FloatArray
    outcome_labels: ClassVar[tuple[Outcome, ...]] = OUTCOMES

    def __post_init__(self) -> None:
        for name in ("outcome", "score", "final_distance_cm", "start_distance_cm", "moves"):
            object.__setattr__(self, name, readonly(getattr(self, name)))
        object.__setattr__(self, "final_q", readonly(self.final_q))

    def __len__(self) -> int:
        return len(self.outcome)

    def outcome_names(self) -> tuple[Outcome, ...]:
        """The outcome of each trial by name."""
        return tuple(OUTCOMES[int(i)] for i in self.outcome)

    def counts(self) -> dict[str, int]:
        """Number of trials per outcome (every outcome listed)."""
        return {o: int(np.sum(self.outcome == i)) for i, o in enumerate(OUTCOMES)}

    def take(self, indices: Index) -> BatchResult:
        """The results at ``indices`` (integer indices, a boolean mask or a slice)."""
        idx = positions(indices, len(self))
        return BatchResult(
            self.outcome[idx],
            self.score[idx],
            self.final_distance_cm[idx],
            self.start_distance_cm[idx],
            self.moves[idx],
            self.final_q[idx],
        )

    @classmethod
    def concatenate(cls, results: Sequence[BatchResult]) -> BatchResult:
        """One result of all trials of ``results``, in order."""
        if not results:
            raise InvalidArgument("concatenate needs at least one result")
        return cls(
            *(
                np.concatenate([getattr(r, f) for r in results])
                for f in (
                    "outcome",
                    "score",
                    "final_distance_cm",
                    "start_distance_cm",
                    "moves",
                    "final_q",
                )
            )
        )


def trial_scores(
    start_hand: FloatArray, final_hand: FloatArray, target: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Score, start distance [m] and final distance [m] of each trial, shapes (n,).

    Args:
        start_hand: Hand positions at the start [m], (n, 3).
        final_hand: Hand positions at the end [m], (n, 3).
        target: Targets [m], (n, 3).
    """
    n = len(target)
    d0, d1 = _norms(start_hand - target), _norms(final_hand - target)
    return scores(d0.reshape(n), d1.reshape(n)), d0.reshape(n), d1.reshape(n)


def row_distances(a: FloatArray, b: FloatArray) -> FloatArray:
    """``float(np.linalg.norm(a[i] - b[i]))`` for every row, shape (n,) [the inputs' unit]."""
    return _norms(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def _norms(d: FloatArray) -> FloatArray:
    """``np.linalg.norm`` of each row, as one call per row computes it (compiled if it can)."""
    from oscar_kit.world.compiled import row_norms

    fast = row_norms(d)
    if fast is not None:
        return fast
    return np.array([float(np.linalg.norm(d[i])) for i in range(len(d))])


def scores(start_distance: FloatArray, final_distance: FloatArray) -> FloatArray:
    """``(d_start - d_final) / d_start`` per trial, 0 where ``d_start`` is 0 (any one unit)."""
    d0 = np.asarray(start_distance, dtype=np.float64)
    d1 = np.asarray(final_distance, dtype=np.float64)
    safe = np.where(d0 > 0.0, d0, 1.0)
    return np.where(d0 > 0.0, (d0 - d1) / safe, 0.0)


def empty_result(nq: int) -> BatchResult:
    """The result of no trials."""
    empty = np.zeros(0)
    return BatchResult(
        np.zeros(0, np.int64), empty, empty, empty, np.zeros(0, np.int64), np.zeros((0, nq))
    )


__all__ = [
    "BatchResult",
    "Index",
    "empty_result",
    "positions",
    "readonly",
    "scores",
    "trial_scores",
]
