"""Drawing in the meshcat tree: the floor, obstacles, arm links, sensor rays and targets.

Each ``draw_*`` function draws under a meshcat node (a ``meshcat.Visualizer`` at some path);
poses are homogeneous 4 x 4 transforms in the world frame, lengths in metres. The geometry
helpers turn URDF shapes (:class:`~oscar_kit.robot.LinkShape`) and obstacles into meshcat
geometry. Contact highlights are drawn hidden; :mod:`oscar_kit.viz.animation` shows them at a
refused move.

Colours: :mod:`oscar_kit.viz.style`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument, URDFError
from oscar_kit.robot import LinkShape, Oscar6
from oscar_kit.scene import Obstacle, Scene
from oscar_kit.sensors import (
    HAND_RADIUS_M,
    SENSOR_DIRECTIONS,
    SENSOR_NAMES,
    SENSOR_RANGE_M,
    ProximitySensors,
)
from oscar_kit.viz._meshcat import mg, mtf
from oscar_kit.viz.style import (
    BACKGROUND_BOTTOM,
    BACKGROUND_TOP,
    COLLISION_GEOMETRY_COLOR,
    CONTACT_COLOR,
    FLOOR_COLOR,
    FLOOR_LINE_COLOR,
    OBSTACLE_COLOR,
    SENSOR_COLOR,
    TARGET_COLOR,
    ArmStyle,
    rgba_to_int,
)

FloatArray = npt.NDArray[np.float64]

#: Radius of the target marker [m].
TARGET_RADIUS_M = 0.03
#: Radius of a sensor ray [m].
SENSOR_RAY_RADIUS_M = 0.003
#: Half-width of the drawn floor square [m] (the arm reaches about 1.2 m).
FLOOR_HALF_WIDTH_M = 1.6
#: Spacing of the floor's grid lines [m].
FLOOR_GRID_M = 0.25
#: Contact highlights are the link's shapes scaled by this, so they cover the link.
CONTACT_SCALE = 1.08
#: A sensor reading below this sees something (a clear sensor reads exactly the range) [m].
_IN_RANGE_M = SENSOR_RANGE_M - 1e-9

# meshcat cylinders are along their local y axis, URDF cylinders along z.
_Y_TO_Z = mtf.rotation_matrix(math.pi / 2.0, [1.0, 0.0, 0.0])


# ---------------------------------------------------------------------- geometry and materials
def translation(p: npt.ArrayLike) -> FloatArray:
    """The transform translating by ``p`` [m]."""
    return np.asarray(mtf.translation_matrix(np.asarray(p, dtype=np.float64)))


def rotation_y_to(direction: FloatArray) -> FloatArray:
    """A rotation taking the local y axis to the unit vector ``direction``."""
    y = np.array([0.0, 1.0, 0.0])
    c = float(np.dot(y, direction))
    if c > 1.0 - 1e-12:
        return np.eye(4)
    if c < -1.0 + 1e-12:
        return np.asarray(mtf.rotation_matrix(math.pi, [0.0, 0.0, 1.0]))
    return np.asarray(mtf.rotation_matrix(math.acos(c), np.cross(y, direction)))


def material(color: int, opacity: float = 1.0) -> Any:
    """A matte Phong material (per-pixel lighting keeps cylinders free of banding)."""
    return mg.MeshPhongMaterial(color=color, opacity=opacity, shininess=8.0)


def shape_geometry(shape: LinkShape) -> tuple[Any, FloatArray]:
    """The meshcat geometry of a URDF shape and its pose in the link frame.

    Raises:
        URDFError: A mesh file cannot be loaded.
    """
    origin = np.array(shape.origin)
    if shape.kind == "sphere":
        return mg.Sphere(shape.size[0]), origin
    if shape.kind == "cylinder":
        return mg.Cylinder(shape.size[1], radius=shape.size[0]), origin @ _Y_TO_Z
    if shape.kind == "box":
        return mg.Box(list(shape.size)), origin
    import trimesh

    try:
        mesh: Any = trimesh.load(shape.filename, force="mesh")
    except Exception as exc:  # trimesh raises assorted types for unreadable files
        raise URDFError(
            f"cannot load mesh {shape.filename!r} of link {shape.link!r}: {exc}"
        ) from exc
    vertices = np.asarray(mesh.vertices, dtype=np.float64) * np.asarray(shape.size)
    return mg.TriangularMeshGeometry(vertices, np.asarray(mesh.faces)), origin


def obstacle_geometry(obstacle: Obstacle) -> tuple[Any, FloatArray]:
    """The meshcat geometry of an obstacle and its pose in the world frame."""
    if obstacle.pose is not None and obstacle.extents is not None:
        return mg.Box([float(e) for e in obstacle.extents]), np.array(obstacle.pose)
    mesh = obstacle.mesh
    # One vertex per face corner: flat shading, as a solid's faces should look.
    vertices = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]
    faces = np.arange(vertices.shape[0] * 3).reshape(-1, 3)
    return mg.TriangularMeshGeometry(vertices.reshape(-1, 3), faces), np.eye(4)


def _shapes_by_link(shapes: Sequence[LinkShape]) -> dict[str, list[LinkShape]]:
    out: dict[str, list[LinkShape]] = {}
    for shape in shapes:
        out.setdefault(shape.link, []).append(shape)
    return out


# ---------------------------------------------------------------------- the static scene
def draw_background(vis: Any) -> None:
    """Hide meshcat's own grid and axes and set the background gradient of the page."""
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    vis["/Background"].set_property("top_color", list(BACKGROUND_TOP))
    vis["/Background"].set_property("bottom_color", list(BACKGROUND_BOTTOM))


def draw_floor(node: Any, visible: bool) -> None:
    """Replace what is under ``node`` by the floor (z = 0) with its grid, or nothing."""
    node.delete()
    if not visible:
        return
    w = FLOOR_HALF_WIDTH_M
    node["plane"].set_object(mg.Box([2 * w, 2 * w, 0.01]), material(FLOOR_COLOR))
    node["plane"].set_transform(translation([0.0, 0.0, -0.005]))
    ticks = np.arange(-w, w + 1e-9, FLOOR_GRID_M)
    segments = []
    for t in ticks:
        segments += [[t, -w, 0.0], [t, w, 0.0], [-w, t, 0.0], [w, t, 0.0]]
    points = np.asarray(segments, dtype=np.float32).T
    points[2] += 0.001  # just above the plane, so the lines do not flicker
    node["grid"].set_object(
        mg.LineSegments(mg.PointsGeometry(points), mg.LineBasicMaterial(color=FLOOR_LINE_COLOR))
    )


def draw_obstacles(node: Any, obstacles: Sequence[Obstacle]) -> None:
    """Replace what is under ``node`` by the obstacles, each with a hidden red contact wireframe.

    Obstacle ``name`` is drawn at ``name/solid``; its highlight is ``name/contact``.
    """
    node.delete()
    for obstacle in obstacles:
        geometry, pose = obstacle_geometry(obstacle)
        item = node[obstacle.name]
        item["solid"].set_object(geometry, material(OBSTACLE_COLOR))
        item["solid"].set_transform(pose)
        hit = item["contact"]
        hit["wire"].set_object(geometry, mg.MeshBasicMaterial(color=CONTACT_COLOR, wireframe=True))
        hit["wire"].set_transform(pose)
        hit.set_property("visible", False)


def draw_target(node: Any, target: npt.ArrayLike) -> None:
    """Draw the target marker at ``target`` [m] at ``node``.

    Raises:
        InvalidArgument: ``target`` is not 3 finite numbers.
    """
    t = np.asarray(target, dtype=np.float64)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise InvalidArgument(f"target must be 3 finite numbers [m], got {target!r}")
    node.set_object(mg.Sphere(TARGET_RADIUS_M), material(TARGET_COLOR))
    node.set_transform(translation(t))


# ---------------------------------------------------------------------- arms
def draw_links(
    node: Any,
    robot: Oscar6,
    style: ArmStyle,
    *,
    collision: bool = False,
    contact_links: Sequence[str] = (),
    solid_links: Sequence[str] | None = None,
    skip_root: bool = False,
) -> None:
    """Draw the arm's link groups under ``node`` (poses are set separately).

    Link ``link`` is the group ``node[link]``: its visual shapes under ``visual``, optionally
    its collision shapes as translucent shells under ``collision``. ``contact_links`` get a
    hidden red overlay under ``contact`` (shown at a refused move); when ``solid_links`` is
    given, only those links are drawn (in red, for the blocked ghost). ``skip_root`` leaves
    out the root link, which never moves (a ghost's would only cover the solid arm's).
    """
    visuals = _shapes_by_link(robot.visual_shapes)
    collisions = _shapes_by_link(robot.collision_shapes) if collision else {}
    for link in robot.link_names:
        if skip_root and robot.parent_link(link) is None:
            continue
        group = node[link]
        for j, shape in enumerate(visuals.get(link, [])):
            geometry, pose = shape_geometry(shape)
            if solid_links is not None:
                # The blocked ghost: the touching links in red; the whole arm, faint, only
                # when nothing was touched (a joint-limit refusal).
                if solid_links and link not in solid_links:
                    continue
                look = material(CONTACT_COLOR, 0.85 if solid_links else 0.25)
            else:
                color = style.color
                alpha = 1.0
                if color is None:
                    color = rgba_to_int(shape.rgba) if shape.rgba else 0xAAAAAA
                    alpha = shape.rgba[3] if shape.rgba else 1.0
                look = material(color, style.opacity * alpha)
            group["visual"][str(j)].set_object(geometry, look)
            group["visual"][str(j)].set_transform(pose)
            if link in contact_links:
                scaled = pose @ np.diag([CONTACT_SCALE] * 3 + [1.0])
                hit = group["contact"]
                hit[str(j)].set_object(geometry, material(CONTACT_COLOR))
                hit[str(j)].set_transform(scaled)
        if link in contact_links:
            group["contact"].set_property("visible", False)
        for j, shape in enumerate(collisions.get(link, [])):
            geometry, pose = shape_geometry(shape)
            look = material(COLLISION_GEOMETRY_COLOR, 0.3)
            group["collision"][str(j)].set_object(geometry, look)
            group["collision"][str(j)].set_transform(pose)


def pose_links(node: Any, robot: Oscar6, q: npt.ArrayLike) -> None:
    """Put the link groups under ``node`` (drawn by :func:`draw_links`) at configuration ``q``."""
    for link, pose in robot.link_transforms(q).items():
        node[link].set_transform(pose)


# ---------------------------------------------------------------------- sensors
def sensor_model(scene: Scene | None, floor: bool) -> ProximitySensors:
    """The proximity sensors in ``scene``, or with no obstacles (and the floor if ``floor``)."""
    return ProximitySensors(scene if scene is not None else Scene([], floor=floor))


def draw_sensors(node: Any) -> None:
    """Draw the six sensor rays under ``node`` (at the hand centre), each of unit length.

    Ray ``name`` starts on the hand sphere's surface; its ``name/beam`` is scaled along the
    ray to the reading and its tip ``name/tip`` (a red dot) marks where it sees something.
    """
    for name, direction in zip(SENSOR_NAMES, SENSOR_DIRECTIONS, strict=True):
        ray = node[name]
        ray.set_transform(translation(HAND_RADIUS_M * direction) @ rotation_y_to(direction))
        _draw_ray(ray)


def _draw_ray(ray: Any) -> None:
    """A unit-length beam along the local y of ``ray``, and its tip (a red dot)."""
    beam = ray["beam"]
    beam["line"].set_object(
        mg.Cylinder(1.0, radius=SENSOR_RAY_RADIUS_M),
        mg.MeshBasicMaterial(color=SENSOR_COLOR),
    )
    beam["line"].set_transform(translation([0.0, 0.5, 0.0]))
    ray["tip"].set_object(
        mg.Sphere(2 * SENSOR_RAY_RADIUS_M), mg.MeshBasicMaterial(color=CONTACT_COLOR)
    )


def sensor_ray(reading: float) -> tuple[float, bool]:
    """Drawn length of a ray reading ``reading`` [m], and whether its tip shows (it sees)."""
    return max(float(reading), 1e-4), bool(reading < _IN_RANGE_M)


def pose_sensors(node: Any, hand: npt.ArrayLike, readings: FloatArray) -> None:
    """Put the rays under ``node`` (drawn by :func:`draw_sensors`) at ``hand`` [m], as read."""
    node.set_transform(translation(hand))
    for name, reading in zip(SENSOR_NAMES, readings, strict=True):
        length, sees = sensor_ray(reading)
        node[name]["beam"].set_property("scale", [1.0, length, 1.0])
        node[name]["tip"].set_transform(translation([0.0, length, 0.0]))
        node[name]["tip"].set_property("visible", sees)


def draw_layout_rays(node: Any, count: int) -> None:
    """Draw ``count`` sensor rays of a layout under ``node`` (``node/<i>``), each of unit
    length along its local y; :func:`pose_layout_rays` places them."""
    for i in range(count):
        _draw_ray(node[str(i)])


def layout_ray_pose(origin: FloatArray, direction: FloatArray) -> FloatArray:
    """The transform of a layout ray that starts at ``origin`` [m] along ``direction``."""
    return translation(origin) @ rotation_y_to(np.asarray(direction, dtype=np.float64))


def pose_layout_rays(
    node: Any, origins: FloatArray, directions: FloatArray, readings_m: FloatArray, range_m: float
) -> None:
    """Place the rays under ``node`` (from :func:`draw_layout_rays`) as read."""
    for i, (o, d, r) in enumerate(zip(origins, directions, readings_m, strict=True)):
        ray = node[str(i)]
        ray.set_transform(layout_ray_pose(o, d))
        length = max(float(r), 1e-4)
        ray["beam"].set_property("scale", [1.0, length, 1.0])
        ray["tip"].set_transform(translation([0.0, length, 0.0]))
        ray["tip"].set_property("visible", bool(r < range_m - 1e-9))


__all__ = [
    "CONTACT_SCALE",
    "FLOOR_GRID_M",
    "FLOOR_HALF_WIDTH_M",
    "SENSOR_RAY_RADIUS_M",
    "TARGET_RADIUS_M",
    "draw_background",
    "draw_floor",
    "draw_layout_rays",
    "draw_links",
    "draw_obstacles",
    "draw_sensors",
    "draw_target",
    "layout_ray_pose",
    "material",
    "obstacle_geometry",
    "pose_layout_rays",
    "pose_links",
    "pose_sensors",
    "rotation_y_to",
    "sensor_model",
    "sensor_ray",
    "shape_geometry",
    "translation",
]
