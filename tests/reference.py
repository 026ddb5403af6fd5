"""Independent geometric references for the tests (closed forms, no FCL)."""

from __future__ import annotations

import numpy as np

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def point_box_distance(p: np.ndarray, pose: np.ndarray, extents: np.ndarray) -> np.ndarray:
    """Euclidean distance from points (..., 3) to a solid oriented box (0 inside)."""
    local = (p - pose[:3, 3]) @ pose[:3, :3]
    excess = np.maximum(np.abs(local) - 0.5 * extents, 0.0)
    return np.linalg.norm(excess, axis=-1)


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p (n, 3) to segments a-b (n, 3)."""
    ab = b - a
    denom = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / denom, 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * ab - p, axis=1)


def golden_min(f, n: int, iters: int = 120) -> np.ndarray:
    """Minimise n convex functions of s in [0, 1] at once (vectorised golden section)."""
    lo, hi = np.zeros(n), np.ones(n)
    for _ in range(iters):
        m1 = hi - _GOLDEN * (hi - lo)
        m2 = lo + _GOLDEN * (hi - lo)
        left = f(m1) < f(m2)
        hi = np.where(left, m2, hi)
        lo = np.where(left, lo, m1)
    s = 0.5 * (lo + hi)
    return np.minimum.reduce([f(s), f(np.zeros(n)), f(np.ones(n))])


def segment_box_distance(
    a: np.ndarray, b: np.ndarray, pose: np.ndarray, extents: np.ndarray
) -> np.ndarray:
    """Distance from segments a-b (n, 3) to a solid box (the distance is convex along s)."""
    return golden_min(lambda s: point_box_distance(a + s[:, None] * (b - a), pose, extents), len(a))


def segment_segment_distance(a0, a1, b0, b1) -> np.ndarray:
    """Distance between segments a0-a1 and b0-b1, each (n, 3)."""
    return golden_min(
        lambda s: point_segment_distance(a0 + s[:, None] * (a1 - a0), b0, b1), len(a0)
    )


def obb_overlap(ca, ra, ha, cb, rb, hb) -> np.ndarray:
    """Separating-axis test of oriented boxes, row by row.

    Centres c (n, 3), rotations r (n, 3, 3), half extents h (n, 3).

    Returns True where the boxes overlap (touching counts as overlap).
    """
    rel = np.einsum("nji,nj->ni", ra, cb - ca)  # centre of b in a's frame
    rot = np.einsum("nji,njk->nik", ra, rb)  # b's axes in a's frame
    absrot = np.abs(rot) + 1e-12
    sep = np.zeros(len(ca), dtype=bool)
    for i in range(3):
        sep |= np.abs(rel[:, i]) > ha[:, i] + np.einsum("nk,nk->n", hb, absrot[:, i, :])
    for k in range(3):
        proj = np.abs(np.einsum("ni,ni->n", rel, rot[:, :, k]))
        sep |= proj > np.einsum("ni,ni->n", ha, absrot[:, :, k]) + hb[:, k]
    for i in range(3):
        for k in range(3):
            i1, i2 = (i + 1) % 3, (i + 2) % 3
            k1, k2 = (k + 1) % 3, (k + 2) % 3
            t = np.abs(rel[:, i2] * rot[:, i1, k] - rel[:, i1] * rot[:, i2, k])
            r_a = ha[:, i1] * absrot[:, i2, k] + ha[:, i2] * absrot[:, i1, k]
            r_b = hb[:, k1] * absrot[:, i, k2] + hb[:, k2] * absrot[:, i, k1]
            sep |= t > r_a + r_b
    return ~sep


def cylinder_surface_points(n_ring: int = 24) -> np.ndarray:
    """Unit-cylinder surface samples (radius 1, z in [-1, 1]): rims, mid ring, cap discs."""
    ang = np.linspace(0.0, 2 * np.pi, n_ring, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    pts = []
    for z in (-1.0, -0.5, 0.0, 0.5, 1.0):
        pts.append(np.column_stack([ring, np.full(n_ring, z)]))
    for z in (-1.0, 1.0):
        pts.append(np.column_stack([0.5 * ring, np.full(n_ring, z)]))
        pts.append(np.array([[0.0, 0.0, z]]))
    return np.concatenate(pts)


def cylinder_points_inside(pose_a, ra, ha, pose_b, rb, hb, unit_points) -> np.ndarray:
    """Whether any surface sample of cylinder a lies strictly inside cylinder b (per row)."""
    local = unit_points[None] * np.stack([ra, ra, ha], axis=1)[:, None, :]
    world = np.einsum("nij,npj->npi", pose_a[:, :3, :3], local) + pose_a[:, None, :3, 3]
    in_b = np.einsum("nji,npj->npi", pose_b[:, :3, :3], world - pose_b[:, None, :3, 3])
    inside = (np.abs(in_b[..., 2]) < hb[:, None]) & (
        in_b[..., 0] ** 2 + in_b[..., 1] ** 2 < (rb**2)[:, None]
    )
    return inside.any(axis=1)
