"""Scenes: the floor (the half-space z <= 0) and solid obstacles given as trimesh meshes.

An obstacle is validated once (non-empty, watertight, positive volume). Boxes, whether given as
``trimesh.primitives.Box`` or as a plain mesh that is exactly a box, are recognised and kept as
an oriented box (pose + extents) so collision checks and sensors treat them exactly; any other
solid is kept as a mesh (convex or not).

The paper's 12 obstacle placements (Moriarty & Miikkulainen 1996, Fig. 4; design §5) are
:func:`paper_placements`; :func:`paper_scene` builds the scene of one of them.
"""

from __future__ import annotations

import hashlib
import math
import operator
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
import trimesh

from oscar_kit.errors import InvalidArgument, InvalidMesh, InvalidPlacement

FloatArray = npt.NDArray[np.float64]
ObstacleKind = Literal["box", "convex", "mesh"]

#: Edge of the paper's cubic boxes [m] (30 x 30 x 30 cm).
PAPER_BOX_SIZE_M = 0.30
#: Height of the box centres above the floor [m].
PAPER_BOX_CENTER_Z_M = 0.50
#: Horizontal distance of the box centres from the base axis, inner and outer ring [m].
PAPER_RING_RADII_M = (0.50, 0.80)
#: Azimuths of the box centres about the base axis, measured from world +x [deg].
PAPER_AZIMUTHS_DEG = (-75.0, -45.0, -15.0, 15.0, 45.0, 75.0)
N_PAPER_PLACEMENTS = len(PAPER_RING_RADII_M) * len(PAPER_AZIMUTHS_DEG)

_BOX_VOLUME_RTOL = 1e-9


def _readonly(a: npt.ArrayLike) -> FloatArray:
    arr = np.array(a, dtype=np.float64)
    arr.setflags(write=False)
    return arr


#: Slack on a bounds distance taken as a lower bound [m] (far above its rounding).
_BOUND_SLACK_M = 1.0e-9


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A solid obstacle in world coordinates.

    Attributes:
        mesh: The solid as a watertight triangle mesh [m], world frame.
        name: Name used in contact reports.
        kind: ``"box"`` (exact oriented box), ``"convex"`` or ``"mesh"``.
        pose: For boxes, the 4x4 world pose of the box centre (read-only), else ``None``.
        extents: For boxes, the full edge lengths along the box axes [m], else ``None``.
    """

    mesh: trimesh.Trimesh
    name: str
    kind: ObstacleKind
    pose: FloatArray | None = None
    extents: FloatArray | None = None

    @classmethod
    def from_mesh(cls, mesh: object, name: str = "obstacle") -> Obstacle:
        """Validate ``mesh`` as a solid and classify it.

        Raises:
            InvalidMesh: Not a ``trimesh.Trimesh``, empty, not watertight, or zero volume.
        """
        if isinstance(mesh, Obstacle):
            return mesh
        if not isinstance(mesh, trimesh.Trimesh):
            raise InvalidMesh(
                f"obstacle {name!r} must be a trimesh.Trimesh (e.g. trimesh.creation.box), "
                f"got {type(mesh).__name__}"
            )
        if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
            raise InvalidMesh(f"obstacle {name!r} is an empty mesh; a solid needs faces")
        if not np.all(np.isfinite(mesh.vertices)):
            raise InvalidMesh(f"obstacle {name!r} has non-finite vertices")
        if not mesh.is_watertight:
            raise InvalidMesh(
                f"obstacle {name!r} is not watertight, so it does not bound a solid; "
                "close its holes (trimesh.repair.fill_holes) or pass its convex hull"
            )
        if not mesh.volume > 0.0:
            raise InvalidMesh(
                f"obstacle {name!r} has volume {mesh.volume:g} m^3; a solid needs positive volume "
                "(check the face winding: mesh.invert() or trimesh.repair.fix_normals)"
            )
        if isinstance(mesh, trimesh.primitives.Box):
            pose, extents = mesh.primitive.transform, mesh.primitive.extents
            return cls(mesh, name, "box", _readonly(pose), _readonly(extents))
        if mesh.is_convex:
            obb = mesh.bounding_box_oriented
            if abs(obb.volume - mesh.volume) <= _BOX_VOLUME_RTOL * mesh.volume:
                pose, extents = obb.primitive.transform, obb.primitive.extents
                return cls(mesh, name, "box", _readonly(pose), _readonly(extents))
            return cls(mesh, name, "convex")
        return cls(mesh, name, "mesh")

    def distance(self, points: npt.ArrayLike, within: float | None = None) -> FloatArray:
        """Euclidean distance from points (n, 3) [m] to this solid; 0 inside or on it.

        Args:
            points: The points [m].
            within: If given [m], a point whose distance is at least ``within`` may read its
                distance to the solid's axis-aligned bounds instead (a lower bound, also at
                least ``within``), so comparisons with ``within`` come out the same. A box is
                always exact; for other solids this skips trimesh's closest-point query for
                points far from the solid.
        """
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if self.pose is not None and self.extents is not None:
            local = (p - self.pose[:3, 3]) @ self.pose[:3, :3]
            excess = np.maximum(np.abs(local) - 0.5 * self.extents, 0.0)
            return np.linalg.norm(excess, axis=1)
        if within is None:
            return self._mesh_distance(p)
        out = self.bounds_distance(p)
        near = out < within + _BOUND_SLACK_M
        if near.any():
            out[near] = self._mesh_distance(p[near])
        return out

    def bounds_distance(self, points: npt.ArrayLike) -> FloatArray:
        """Distance from points (n, 3) [m] to the solid's axis-aligned bounds (0 inside them):
        a lower bound of :meth:`distance`."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        lo, hi = self.bounds
        return np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=1)

    def _mesh_distance(self, p: FloatArray) -> FloatArray:
        _, dist, _ = trimesh.proximity.closest_point(self.mesh, p)
        return np.where(self.mesh.contains(p), 0.0, dist)

    @property
    def bounds(self) -> FloatArray:
        """Axis-aligned bounds ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` [m] (read-only;
        taken from the mesh once, as the obstacle is fixed)."""
        cached: FloatArray | None = self.__dict__.get("_bounds")
        if cached is None:
            cached = _readonly(np.array(self.mesh.bounds, dtype=np.float64))
            object.__setattr__(self, "_bounds", cached)
        return cached


def box(
    center: npt.ArrayLike, extents: npt.ArrayLike, yaw: float = 0.0, name: str = "box"
) -> Obstacle:
    """An oriented box obstacle.

    Args:
        center: Centre of the box in the world frame [m], shape (3,).
        extents: Full edge lengths [m], shape (3,), all positive.
        yaw: Rotation about world z [rad].
        name: Name used in contact reports.
    """
    c = np.asarray(center, dtype=np.float64)
    e = np.asarray(extents, dtype=np.float64)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise InvalidArgument(f"box center must be 3 finite numbers [m], got {center!r}")
    if e.shape != (3,) or not np.all(np.isfinite(e)) or not np.all(e > 0):
        raise InvalidArgument(f"box extents must be 3 positive numbers [m], got {extents!r}")
    if not math.isfinite(yaw):
        raise InvalidArgument(f"box yaw must be finite [rad], got {yaw!r}")
    pose = trimesh.transformations.rotation_matrix(yaw, [0.0, 0.0, 1.0])
    pose[:3, 3] = c
    return Obstacle.from_mesh(trimesh.primitives.Box(extents=e, transform=pose), name)


@dataclass(frozen=True)
class Placement:
    """One of the paper's 12 box placements.

    Attributes:
        index: ``ring * 6 + azimuth order`` (0..11).
        ring: 0 = inner ring, 1 = outer ring.
        radius_m: Horizontal distance of the box centre from the base axis [m].
        azimuth_deg: Azimuth of the box centre from world +x [deg]; the box is turned by it so
            one face looks at the base axis.
        center: World position of the box centre [m].
        size_m: Edge of the cube [m].
    """

    index: int
    ring: int
    radius_m: float
    azimuth_deg: float
    center: tuple[float, float, float]
    size_m: float

    def obstacle(self) -> Obstacle:
        """The box of this placement as an :class:`Obstacle`."""
        return box(
            self.center,
            (self.size_m,) * 3,
            yaw=math.radians(self.azimuth_deg),
            name=f"box{self.index}",
        )


def paper_placements() -> tuple[Placement, ...]:
    """The 12 box placements of design §5 in index order."""
    placements = []
    for ring, radius in enumerate(PAPER_RING_RADII_M):
        for order, azimuth in enumerate(PAPER_AZIMUTHS_DEG):
            a = math.radians(azimuth)
            center = (radius * math.cos(a), radius * math.sin(a), PAPER_BOX_CENTER_Z_M)
            placements.append(
                Placement(
                    index=ring * len(PAPER_AZIMUTHS_DEG) + order,
                    ring=ring,
                    radius_m=radius,
                    azimuth_deg=azimuth,
                    center=center,
                    size_m=PAPER_BOX_SIZE_M,
                )
            )
    return tuple(placements)


def _placement_index(k: object) -> int:
    if isinstance(k, bool):
        raise InvalidPlacement(k, N_PAPER_PLACEMENTS)
    try:
        index = operator.index(k)  # type: ignore[arg-type]
    except TypeError:
        raise InvalidPlacement(k, N_PAPER_PLACEMENTS) from None
    if not 0 <= index < N_PAPER_PLACEMENTS:
        raise InvalidPlacement(k, N_PAPER_PLACEMENTS)
    return int(index)


class Scene:
    """The floor plus a set of solid obstacles.

    Args:
        obstacles: Obstacles as ``trimesh.Trimesh`` solids or :class:`Obstacle`.
        floor: Whether the floor (the half-space z <= 0) is present.
        name: A label for reports.
        placement: The paper placement index this scene was built from, if any.

    Raises:
        InvalidMesh: An obstacle is not a valid solid.
    """

    def __init__(
        self,
        obstacles: Iterable[trimesh.Trimesh | Obstacle] = (),
        floor: bool = True,
        *,
        name: str = "scene",
        placement: int | None = None,
    ) -> None:
        items = list(obstacles) if not isinstance(obstacles, trimesh.Trimesh) else [obstacles]
        # An Obstacle keeps its own name; a bare mesh is named by its position.
        self.obstacles: tuple[Obstacle, ...] = tuple(
            Obstacle.from_mesh(m, f"obstacle{i}") for i, m in enumerate(items)
        )
        names = [o.name for o in self.obstacles]
        if len(set(names)) != len(names):
            raise InvalidArgument(f"obstacle names must be unique, got {names}")
        self.floor = bool(floor)
        self.name = name
        self.placement = placement

    def digest(self) -> bytes:
        """16 bytes that name the scene's geometry (every obstacle's vertices and faces, in
        order, and the floor): equal for equal scenes, whichever world or index holds them
        (the key of a trial's sensor noise, :func:`~oscar_kit.world.layout.trial_noise_keys`)."""
        cached: bytes | None = getattr(self, "_digest", None)
        if cached is None:
            h = hashlib.blake2b(b"floor" if self.floor else b"nofloor", digest_size=16)
            for o in self.obstacles:
                h.update(np.ascontiguousarray(o.mesh.vertices, dtype=np.float64).tobytes())
                h.update(np.ascontiguousarray(o.mesh.faces, dtype=np.int64).tobytes())
            cached = h.digest()
            self._digest = cached
        return cached

    def obstacle_distance(self, point: npt.ArrayLike) -> float:
        """Distance from a point [m] to the nearest obstacle (0 inside one; inf if none)."""
        p = np.asarray(point, dtype=np.float64).reshape(1, 3)
        if all(o.pose is not None for o in self.obstacles):  # boxes: exact and cheap
            return min((float(o.distance(p)[0]) for o in self.obstacles), default=math.inf)
        # Nearest bounds first; an obstacle whose bounds are farther than the nearest
        # distance so far cannot be nearer (the same minimum as measuring them all).
        lower = [float(o.bounds_distance(p)[0]) for o in self.obstacles]
        best = math.inf
        for i in np.argsort(lower, kind="stable").tolist():
            if lower[i] - _BOUND_SLACK_M > best:
                break
            best = min(best, float(self.obstacles[i].distance(p)[0]))
        return best

    def __repr__(self) -> str:
        names = [o.name for o in self.obstacles]
        return f"Scene({self.name!r}, obstacles={names}, floor={self.floor})"


def paper_scene(k: int) -> Scene:
    """The scene of paper placement ``k`` (one 30 cm box) with the floor.

    Raises:
        InvalidPlacement: ``k`` is not an integer in ``range(12)``.
    """
    index = _placement_index(k)
    placement = paper_placements()[index]
    return Scene([placement.obstacle()], floor=True, name=f"paper{index}", placement=index)


def paper_scenes() -> Sequence[Scene]:
    """All 12 paper scenes in placement order."""
    return tuple(paper_scene(k) for k in range(N_PAPER_PLACEMENTS))


__all__ = [
    "N_PAPER_PLACEMENTS",
    "PAPER_AZIMUTHS_DEG",
    "PAPER_BOX_CENTER_Z_M",
    "PAPER_BOX_SIZE_M",
    "PAPER_RING_RADII_M",
    "Obstacle",
    "Placement",
    "Scene",
    "box",
    "paper_placements",
    "paper_scene",
    "paper_scenes",
]
