"""Conservative proximity tests of capsules, boxes and segments, vectorised over many pairs.

Why: the batched rollout's broad phase must rule out, for thousands of (link, obstacle) and
(link, link) pairs per move, every pair that cannot touch, so that python-fcl's exact narrow
phase runs only for the few that can. Each link shape is wrapped in a capsule (a cylinder's
capsule contains it; a sphere is a capsule of zero length), and

* capsule vs oriented box uses the separating-axis theorem with the box's three face normals
  and the three cross products of the capsule axis with the box axes (Gottschalk, Lin & Manocha
  1996, "OBBTree"; Ericson 2005, *Real-Time Collision Detection*, §4.4 and §5.2). An axis that
  separates proves the shapes apart, so the test never misses a contact; it can only report a
  pair near a box edge as "near" when it is not, which the narrow phase then settles;
* capsule vs capsule uses the distance between the two axis segments (Ericson 2005, §5.1.9).

All functions are elementwise over leading axes.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from oscar_kit.world.arrays import any3

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def to_box_frame(v: FloatArray, rotation: FloatArray) -> FloatArray:
    """Components of vectors ``v`` (..., 3) along the columns of ``rotation`` (..., 3, 3)."""
    return (
        v[..., 0, None] * rotation[..., 0, :]
        + v[..., 1, None] * rotation[..., 1, :]
        + v[..., 2, None] * rotation[..., 2, :]
    )


def capsule_box_separated(
    center_local: FloatArray, half_local: FloatArray, radius: FloatArray, half_extents: FloatArray
) -> BoolArray:
    """Whether a separating axis proves a capsule and a box apart.

    Args:
        center_local: Capsule centre in the box frame (relative to the box centre) [m], (..., 3).
        half_local: Capsule half axis (centre to one end) in the box frame [m], (..., 3).
        radius: Capsule radius [m], shape (...).
        half_extents: Box half edge lengths [m], (..., 3).

    Returns:
        ``True`` where the two solids certainly do not touch.
    """
    m, h, e, r = center_local, half_local, half_extents, radius
    ah = np.abs(h)
    face = any3(np.abs(m) > ah + e + r[..., None])
    mx, my, mz = m[..., 0], m[..., 1], m[..., 2]
    hx, hy, hz = h[..., 0], h[..., 1], h[..., 2]
    ax, ay, az = ah[..., 0], ah[..., 1], ah[..., 2]
    ex, ey, ez = e[..., 0], e[..., 1], e[..., 2]
    # Axis h x e_k: the capsule axis projects to a point; the sphere to r |h x e_k|.
    edge_x = np.abs(hz * my - hy * mz) > ey * az + ez * ay + r * np.sqrt(hy * hy + hz * hz)
    edge_y = np.abs(hx * mz - hz * mx) > ex * az + ez * ax + r * np.sqrt(hx * hx + hz * hz)
    edge_z = np.abs(hy * mx - hx * my) > ex * ay + ey * ax + r * np.sqrt(hx * hx + hy * hy)
    return face | edge_x | edge_y | edge_z


def point_segment_distance(p: FloatArray, a: FloatArray, d: FloatArray) -> FloatArray:
    """Distance [m] from points ``p`` to segments ``a + s d``, ``s`` in [0, 1] (all (..., 3))."""
    dd = _dot(d, d)
    s = np.clip(_dot(p - a, d) / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
    gap = p - (a + s[..., None] * d)
    return np.sqrt(_dot(gap, gap))


def segment_distance(
    center_a: FloatArray, half_a: FloatArray, center_b: FloatArray, half_b: FloatArray
) -> FloatArray:
    """Distance [m] between segments given by centre and half vector (..., 3) each.

    Ericson (2005, §5.1.9): the closest parameters of the two lines, clamped to the segments,
    each re-solved for the other's clamped value; segments of zero length are points. For
    nearly parallel segments the parameters are ill-conditioned, but the distance varies
    along them only by their length times the sine of their angle, so the result exceeds the
    true distance by far less (~1e-8 m) than the broad-phase margin.
    """
    p1, d1 = center_a - half_a, 2.0 * half_a
    p2, d2 = center_b - half_b, 2.0 * half_b
    r = p1 - p2
    a = _dot(d1, d1)
    e = _dot(d2, d2)
    f = _dot(d2, r)
    c = _dot(d1, r)
    b = _dot(d1, d2)
    has_a, has_e = a > _TINY, e > _TINY
    safe_a = np.where(has_a, a, 1.0)
    safe_e = np.where(has_e, e, 1.0)
    denom = a * e - b * b
    general = np.clip((b * f - c * e) / np.where(denom > 0.0, denom, 1.0), 0.0, 1.0)
    s = np.where(denom > 0.0, general, 0.0)
    t = (b * s + f) / safe_e
    s = np.where(t < 0.0, -c / safe_a, np.where(t > 1.0, (b - c) / safe_a, s))
    t = np.clip(t, 0.0, 1.0)
    # A point for the second segment: t = 0 and s from the first; for the first: s = 0.
    s = np.where(has_e, s, -c / safe_a)
    t = np.where(has_a, t, np.clip(f / safe_e, 0.0, 1.0))
    s = np.where(has_a, np.clip(s, 0.0, 1.0), 0.0)
    t = np.where(has_e, t, 0.0)
    gap = (p1 + s[..., None] * d1) - (p2 + t[..., None] * d2)
    return np.sqrt(_dot(gap, gap))


#: Squared length [m^2] below which a segment is a point.
_TINY = 1e-24


__all__ = [
    "capsule_box_separated",
    "point_segment_distance",
    "segment_distance",
    "to_box_frame",
]
