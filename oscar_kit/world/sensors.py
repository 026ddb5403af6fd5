"""The six hand proximity sensors (Moriarty & Miikkulainen 1996, §4.2; design §3), for a batch.

Each sensor is a ray along a world axis that starts on the surface of the hand sphere and
reports the distance to the first obstacle or floor surface it meets, up to a range of 10 cm.
Readings are in centimetres (the paper's unit, used at the observation boundary only); a sensor
that sees nothing within range reads exactly the range, 10.0 cm. A ray that starts inside a
solid reads 0.

Boxes are intersected exactly by the slab test and the floor (the solid z <= 0) as a plane, for
all arms × 6 rays × boxes in one set of array operations; any other obstacle with trimesh's ray
casting against its triangles (:func:`ray_mesh_distance`), all rays of a scene in one call. A
reading (capped at the range) casts only the rays that can reach the obstacle's bounds within
the range (:func:`mesh_distances`). This is the one implementation of the sensors:
:class:`oscar_kit.ProximitySensors` reads one hand through it.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument
from oscar_kit.scene import Obstacle, Scene
from oscar_kit.world.arrays import any3, max3, min3, some

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
#: Centre of the stand-in box that pads scenes with fewer boxes than others [m]: so far away
#: that no sensor sees it and no link reaches it.
PAD_CENTER_M = 1.0e6

#: Sensor directions in the world frame, in observation order.
SENSOR_DIRECTIONS: FloatArray = np.array(
    [[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0], [0, 1.0, 0], [0, 0, 1.0], [0, 0, -1.0]]
)
SENSOR_DIRECTIONS.setflags(write=False)
#: Labels of the sensors, in observation order (the paper's names for world -x, +x, -y, +y, +z, -z).
SENSOR_NAMES = ("behind", "front", "left", "right", "above", "below")
#: Sensor range [m].
SENSOR_RANGE_M = 0.10
#: Default hand-sphere radius [m] (design §2).
HAND_RADIUS_M = 0.05


def ray_mesh_distance(
    origins: FloatArray, directions: FloatArray, obstacle: Obstacle
) -> FloatArray:
    """Distance along each ray to a general solid mesh (trimesh ray casting)."""
    mesh = obstacle.mesh
    out = np.full(len(origins), np.inf)
    inside = mesh.contains(origins)
    locations, index_ray, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=True)
    if len(index_ray):
        t = np.einsum("ij,ij->i", locations - origins[index_ray], directions[index_ray])
        np.minimum.at(out, index_ray, np.where(t >= 0.0, t, np.inf))
    out[inside] = 0.0
    return out


#: Margin around an obstacle's bounds when rays are culled [m]: far above the rounding of
#: trimesh's single-precision ray casting, so that no hit within reach is culled.
CULL_MARGIN_M = 1.0e-4


def mesh_distances(
    origins: FloatArray,
    directions: FloatArray,
    obstacle: Obstacle,
    reach_m: float | None = None,
) -> FloatArray:
    """:func:`ray_mesh_distance`, casting only the rays that meet the obstacle's axis-aligned
    bounds (padded by :data:`CULL_MARGIN_M`) within ``reach_m`` [m] of their origin.

    A culled ray reads ``inf``; every hit of a ray within ``reach_m`` lies in the bounds, so
    distances capped at ``reach_m`` are those of casting every ray. ``None`` casts them all.
    """
    if reach_m is None:
        return ray_mesh_distance(origins, directions, obstacle)
    lo, hi = obstacle.bounds
    center, half = 0.5 * (lo + hi), 0.5 * (hi - lo) + CULL_MARGIN_M
    parallel = np.abs(directions) < 1e-15
    entry = slab_distances(origins - center, parallel, np.where(parallel, 1.0, directions), half)
    near = entry <= reach_m
    out = np.full(len(origins), np.inf)
    if near.any():
        out[near] = ray_mesh_distance(origins[near], directions[near], obstacle)
    return out


class SceneBoxes:
    """The box obstacles of a list of scenes as padded arrays, indexed by scene.

    Args:
        scenes: The scenes.
        mesh_bounds: Also list every obstacle that is not a box, as its axis-aligned bounds
            (a conservative stand-in for broad phases; the sensors keep it ``False``).

    Attributes:
        center: Box centres, shape (scenes, boxes, 3) [m].
        rotation: Box orientations (columns = box axes), shape (scenes, boxes, 3, 3).
        half: Half edge lengths, shape (scenes, boxes, 3) [m].
        radius: Radius of each box's bounding sphere, (scenes, boxes) [m].
        index: Obstacle index of each box in its scene (-1 for padding), (scenes, boxes).
        meshes: Per scene, the ``(index, obstacle)`` pairs that are not boxes.
    """

    def __init__(self, scenes: Sequence[Scene], *, mesh_bounds: bool = False) -> None:
        if not scenes:
            raise InvalidArgument("at least one scene is needed")
        boxes = [
            [(i, o) for i, o in enumerate(s.obstacles) if mesh_bounds or o.pose is not None]
            for s in scenes
        ]
        k = max(1, max(len(b) for b in boxes))
        n = len(scenes)
        self.center = np.full((n, k, 3), PAD_CENTER_M)
        self.rotation = np.broadcast_to(np.eye(3), (n, k, 3, 3)).copy()
        self.half = np.full((n, k, 3), 1e-3)
        self.index = np.full((n, k), -1, dtype=np.int64)
        self.extents = np.full((n, k, 3), 2e-3)
        for s, items in enumerate(boxes):
            for j, (i, o) in enumerate(items):
                pose, extents = _box(o)
                self.center[s, j] = pose[:3, 3]
                self.rotation[s, j] = pose[:3, :3]
                self.extents[s, j] = extents
                self.half[s, j] = 0.5 * np.asarray(extents)
                self.index[s, j] = i
        self.radius = np.sqrt((self.half**2).sum(axis=-1))
        self.meshes: tuple[tuple[tuple[int, Obstacle], ...], ...] = tuple(
            tuple((i, o) for i, o in enumerate(s.obstacles) if o.pose is None) for s in scenes
        )
        for a in (self.center, self.rotation, self.half, self.index, self.extents, self.radius):
            a.setflags(write=False)

    @property
    def n_boxes(self) -> int:
        """Boxes per scene after padding."""
        return int(self.center.shape[1])


def _box(obstacle: Obstacle) -> tuple[FloatArray, FloatArray]:
    """Pose and extents of a box, or of the axis-aligned bounds of any other solid."""
    if obstacle.pose is not None and obstacle.extents is not None:
        return obstacle.pose, obstacle.extents
    lo, hi = obstacle.bounds
    pose = np.eye(4)
    pose[:3, 3] = 0.5 * (lo + hi)
    return pose, hi - lo


def scene_groups(scene: IntArray) -> list[tuple[int, slice | IntArray]]:
    """The rows of each scene: slices when ``scene`` is sorted, index arrays otherwise."""
    if not len(scene):
        return []
    if np.all(scene[1:] >= scene[:-1]):
        cuts = [0, *(np.flatnonzero(scene[1:] != scene[:-1]) + 1).tolist(), len(scene)]
        return [(int(scene[a]), slice(a, b)) for a, b in itertools.pairwise(cuts)]
    return [(int(s), np.flatnonzero(scene == s)) for s in np.unique(scene)]


def slab_distances(
    local_o: FloatArray, parallel: npt.NDArray[np.bool_], safe_d: FloatArray, half: FloatArray
) -> FloatArray:
    """Distance along rays to boxes by the slab test, in each box's frame; ``inf`` on a miss.

    Args:
        local_o: Ray origins in the box frame, (..., 3) [m].
        parallel: Whether the ray is parallel to each box axis, (..., 3).
        safe_d: Ray directions in the box frame, 1.0 where parallel, (..., 3).
        half: Half edge lengths, broadcastable to (..., 3) [m].
    """
    t1 = (-half - local_o) / safe_d
    t2 = (half - local_o) / safe_d
    t_lo = np.where(parallel, -np.inf, np.minimum(t1, t2))
    t_hi = np.where(parallel, np.inf, np.maximum(t1, t2))
    outside_slab = parallel & (np.abs(local_o) > half)
    t_near = max3(t_lo)
    t_far = min3(t_hi)
    hit = (t_near <= t_far) & (t_far >= 0.0) & ~any3(outside_slab)
    return np.where(hit, np.maximum(t_near, 0.0), np.inf)


class BatchSensors:
    """Proximity sensors of many hands, each hand in one of a fixed list of scenes.

    Args:
        scenes: The scenes, indexed by the ``scene`` argument of :meth:`read_cm`.
        hand_radius_m: Radius of the hand sphere the rays start from [m].
        range_m: Sensor range [m].
    """

    def __init__(
        self,
        scenes: Sequence[Scene],
        hand_radius_m: float = HAND_RADIUS_M,
        range_m: float = SENSOR_RANGE_M,
    ) -> None:
        if not (np.isfinite(hand_radius_m) and hand_radius_m >= 0.0):
            raise InvalidArgument(f"hand_radius_m must be >= 0 [m], got {hand_radius_m!r}")
        if not (np.isfinite(range_m) and range_m > 0.0):
            raise InvalidArgument(f"range_m must be > 0 [m], got {range_m!r}")
        self.scenes = tuple(scenes)
        self.hand_radius_m = float(hand_radius_m)
        self.range_m = float(range_m)
        # Rounded so that a clear sensor reads exactly 10.0 cm, not 0.1 * 100 = 10.000000000000002.
        self.range_cm = round(self.range_m * 100.0, 9)
        self.boxes = SceneBoxes(self.scenes)
        self.floor = np.array([s.floor for s in self.scenes])
        self._offsets = hand_radius_m * SENSOR_DIRECTIONS
        rot = self.boxes.rotation
        # Ray directions in each box frame, as ``directions @ rot`` of the serial slab test.
        local_d = np.stack(
            [[SENSOR_DIRECTIONS @ rot[s, j] for j in range(rot.shape[1])] for s in range(len(rot))]
        )
        self._parallel = np.abs(local_d) < 1e-15
        self._safe_d = np.where(self._parallel, 1.0, local_d)
        self._has_mesh = np.array([bool(m) for m in self.boxes.meshes])
        self._any_mesh = bool(self._has_mesh.any())

    def distances_m(
        self, hand: FloatArray, scene: IntArray, reach_m: float | None = None
    ) -> FloatArray:
        """Uncapped distances [m] along the six rays of each hand, shape (n, 6).

        Args:
            hand: Hand-sphere centres [m], shape (n, 3).
            scene: Scene index of each hand, shape (n,).
            reach_m: If given, distances beyond it may read ``inf`` for obstacles that are
                not boxes (:func:`mesh_distances`; what :meth:`read_cm` caps is the same).
        """
        origins = hand[:, None, :] + self._offsets  # (n, 6, 3)
        best = np.full(origins.shape[:2], np.inf)
        floor = self.floor[scene]
        if some(floor):
            oz = origins[:, :, 2]
            dz = SENSOR_DIRECTIONS[:, 2]
            down = dz < 0.0
            safe = np.where(down, dz, -1.0)
            plane = np.where(oz <= 0.0, 0.0, np.where(down, oz / -safe, np.inf))
            best = np.where(floor[:, None], np.minimum(best, plane), best)
        b = self.boxes
        parallel, safe_d = self._parallel[scene], self._safe_d[scene]  # (n, k, 6, 3)
        # Ray origins in each box frame, ``(origins - centre) @ rot`` as the serial test: one
        # matrix product per scene and box (the same sums as the serial (6, 3) @ (3, 3)).
        local_o = np.empty(parallel.shape)
        for s, rows in scene_groups(scene):
            o = origins[rows]
            for j in range(b.n_boxes):
                d = (o - b.center[s, j]).reshape(-1, 3)
                local_o[rows, j] = (d @ b.rotation[s, j]).reshape(-1, 6, 3)
        dist = slab_distances(local_o, parallel, safe_d, b.half[scene][:, :, None, :])
        for j in range(b.n_boxes):
            best = np.minimum(best, dist[:, j])
        if self._any_mesh and some(self._has_mesh[scene]):
            for s, rows in scene_groups(scene):
                if not self._has_mesh[s]:
                    continue
                o = origins[rows].reshape(-1, 3)
                d = np.broadcast_to(SENSOR_DIRECTIONS, origins[rows].shape).reshape(-1, 3)
                for _, obstacle in b.meshes[s]:
                    dist = mesh_distances(o, d, obstacle, reach_m).reshape(-1, 6)
                    best[rows] = np.minimum(best[rows], dist)
        return best

    def read_cm(self, hand: FloatArray, scene: IntArray) -> FloatArray:
        """Sensor readings [cm], shape (n, 6); exactly the range (10.0) when nothing is near."""
        return np.minimum(self.distances_m(hand, scene, self.range_m) * 100.0, self.range_cm)


__all__ = [
    "CULL_MARGIN_M",
    "HAND_RADIUS_M",
    "PAD_CENTER_M",
    "SENSOR_DIRECTIONS",
    "SENSOR_NAMES",
    "SENSOR_RANGE_M",
    "BatchSensors",
    "SceneBoxes",
    "mesh_distances",
    "ray_mesh_distance",
    "scene_groups",
    "slab_distances",
]
