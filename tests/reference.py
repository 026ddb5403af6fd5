"""Independent references for the tests: closed-form geometry (no FCL), proximity readings by
face-by-face ray casting, and yourdfpy forward kinematics (no Pinocchio)."""

from __future__ import annotations

import numpy as np

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


_FACES_CACHE: dict[bytes, tuple[np.ndarray, ...]] = {}


def box_faces(pose: np.ndarray, extents: np.ndarray) -> tuple[np.ndarray, ...]:
    """The six faces of an oriented box, built from its eight world-space corners.

    Returns ``(origin, edge1, edge2, normal)``, each (6, 3): face ``f`` is the parallelogram
    ``origin[f] + s * edge1[f] + t * edge2[f]`` for ``s, t`` in [0, 1], ``normal[f]`` its unit
    outward normal (pointing away from the corners' centroid).
    """
    key = np.asarray(pose, dtype=float).tobytes() + np.asarray(extents, dtype=float).tobytes()
    if key in _FACES_CACHE:
        return _FACES_CACHE[key]
    bits = np.array([[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)], dtype=float)
    corners = pose[:3, 3] + ((bits - 0.5) * np.asarray(extents)) @ pose[:3, :3].T
    centroid = corners.mean(axis=0)

    def corner(b: list[int]) -> np.ndarray:
        return corners[4 * b[0] + 2 * b[1] + b[2]]

    origins, edges1, edges2, normals = [], [], [], []
    for axis in range(3):
        u, v = (a for a in range(3) if a != axis)
        for side in (0, 1):
            base = [0, 0, 0]
            base[axis] = side
            along_u, along_v = list(base), list(base)
            along_u[u] = along_v[v] = 1
            o = corner(base)
            e1 = corner(along_u) - o
            e2 = corner(along_v) - o
            n = np.cross(e1, e2)
            n /= np.linalg.norm(n)
            if np.dot(n, o - centroid) < 0.0:
                n = -n
            origins.append(o)
            edges1.append(e1)
            edges2.append(e2)
            normals.append(n)
    faces = (np.array(origins), np.array(edges1), np.array(edges2), np.array(normals))
    for array in faces:
        array.setflags(write=False)
    _FACES_CACHE[key] = faces
    return faces


def point_box_distance(p: np.ndarray, pose: np.ndarray, extents: np.ndarray) -> np.ndarray:
    """Euclidean distance from points (..., 3) to a solid oriented box (0 inside).

    Face by face, not in the box frame: outside the box the nearest point lies on its
    boundary, the union of the six faces, so the distance is the smallest distance to a face
    rectangle, from the point's coordinates along the face's two edges and its normal (the
    nearest point of the rectangle clips the edge coordinates to the edges); a point behind
    every face plane is inside.
    """
    o, e1, e2, n = box_faces(pose, extents)
    lengths = np.concatenate([np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1)])
    axes = np.concatenate([np.concatenate([e1, e2]) / lengths[:, None], n])  # (18, 3)
    offsets = np.einsum("fk,fk->f", np.concatenate([o, o, o]), axes)
    pts = np.asarray(p, dtype=float)
    rows = np.ascontiguousarray(pts.reshape(-1, 3).T)  # (3, n)
    # Per face and point: coordinates along the face's edge 1, edge 2 (rows 0-11) and the
    # height above its plane (rows 12-17), measured from the face's origin corner.
    coords = axes[:, :1] * rows[0] + axes[:, 1:2] * rows[1] + axes[:, 2:] * rows[2]
    coords -= offsets[:, None]
    edge = coords[:12]
    edge -= np.clip(edge, 0.0, lengths[:, None])  # in-plane distance beyond the edges
    height = coords[12:]
    inside = height.max(axis=0) <= 0.0
    np.square(coords, out=coords)
    to_face = np.sqrt((edge[:6] + edge[6:] + height).min(axis=0))
    return np.where(inside, 0.0, to_face).reshape(pts.shape[:-1])


#: The proximity sensors' world directions in observation order (design §3): -x, +x, -y, +y,
#: +z, -z, written out here rather than imported.
SENSOR_AXES = np.array(
    [
        [-1.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ]
)


def ray_box_faces_distance(
    origin: np.ndarray, direction: np.ndarray, pose: np.ndarray, extents: np.ndarray
) -> float:
    """Distance along one ray to a solid oriented box: 0 if it starts inside, else the nearest
    crossing of a face parallelogram (ray/plane intersection, then the hit's edge parameters
    in [0, 1]); ``inf`` on a miss."""
    o, e1, e2, n = box_faces(pose, extents)
    if np.all(np.einsum("fk,fk->f", origin - o, n) <= 0.0):  # behind every face plane
        return 0.0
    best = np.inf
    for f in range(6):
        denom = float(direction @ n[f])
        if abs(denom) < 1e-15:
            continue  # parallel to the face's plane: crosses it nowhere
        t = float((o[f] - origin) @ n[f]) / denom
        if t < 0.0:
            continue
        w = origin + t * direction - o[f]
        s1 = float(w @ e1[f]) / float(e1[f] @ e1[f])
        s2 = float(w @ e2[f]) / float(e2[f] @ e2[f])
        if 0.0 <= s1 <= 1.0 and 0.0 <= s2 <= 1.0:
            best = min(best, t)
    return best


def ray_floor_distance(origin: np.ndarray, direction: np.ndarray) -> float:
    """Distance along one ray to the solid floor z <= 0: 0 from inside it, ``inf`` if the ray
    does not go down."""
    if origin[2] <= 0.0:
        return 0.0
    if direction[2] >= 0.0:
        return np.inf
    return float(origin[2] / -direction[2])


def sensor_readings_cm(
    hand: np.ndarray,
    boxes: list[tuple[np.ndarray, np.ndarray]],
    floor: bool,
    hand_radius_m: float = 0.05,
    range_cm: float = 10.0,
) -> np.ndarray:
    """The six proximity readings [cm] of a hand sphere centred at ``hand`` [m].

    Each ray starts on the sphere's surface along its world axis (:data:`SENSOR_AXES`) and
    reads the distance to the first box (``(pose, extents)``) or floor it meets, capped at
    ``range_cm`` (exactly ``range_cm`` when nothing is in range).
    """
    out = np.full(6, range_cm)
    for k, d in enumerate(SENSOR_AXES):
        origin = np.asarray(hand, dtype=float) + hand_radius_m * d
        hits = [ray_box_faces_distance(origin, d, pose, ext) for pose, ext in boxes]
        if floor:
            hits.append(ray_floor_distance(origin, d))
        nearest = min(hits, default=np.inf)
        if nearest * 100.0 < range_cm:
            out[k] = nearest * 100.0
    return out


class UrdfKinematics:
    """Forward kinematics of a URDF with yourdfpy (its own scene graph; no Pinocchio)."""

    def __init__(self, urdf_path: str) -> None:
        import yourdfpy

        self.urdf = yourdfpy.URDF.load(
            urdf_path,
            build_scene_graph=True,
            load_meshes=False,
            build_collision_scene_graph=False,
            load_collision_meshes=False,
        )
        self.base = self.urdf.base_link

    def pose(self, q: np.ndarray, link: str) -> np.ndarray:
        """World (root-link) pose of ``link`` at ``q`` (actuated joints in URDF order), 4x4."""
        self.urdf.update_cfg(np.asarray(q, dtype=float))
        return np.array(self.urdf.get_transform(link, self.base))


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
