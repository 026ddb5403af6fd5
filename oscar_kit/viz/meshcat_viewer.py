"""The meshcat viewer: the OSCAR-6 arm, floor, obstacles, target, trail, sensors and contacts.

A :class:`MeshcatViewer` either starts its own meshcat server on 127.0.0.1 (and stops it when it
closes) or attaches to a running one by its ZMQ URL. It draws

* the arm's **visual** geometry (``robot.visual_shapes``) at the link poses of
  ``robot.link_transforms(q)``; optionally its collision geometry as translucent shells;
* the floor (z = 0) and the scene's obstacles (world-frame trimesh solids);
* per episode: the target, the hand's trail (a dot per move, appearing as the hand passes),
  optionally the six proximity-sensor rays (from the hand sphere's surface, as long as the
  reading, :data:`oscar_kit.sensors.SENSOR_DIRECTIONS`), and for a refused move the links in
  contact in red plus a red ghost of the arm where the refused move would have put it.

:meth:`MeshcatViewer.play` animates several episodes of one trial in one meshcat animation:
the first arm solid in its URDF colours, the others ghosted in other colours; move ``k`` ends at
``k * move_duration_s``. :meth:`MeshcatViewer.save_html` writes meshcat's self-contained page
(``static_html``) with a fixed camera and an HTML colour key; live, the key is printed and
shown in :meth:`MeshcatViewer.jupyter_cell`.

Colours: :mod:`oscar_kit.viz.style`.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument, URDFError, ViewerError
from oscar_kit.robot import LinkShape, Oscar6
from oscar_kit.scene import Obstacle, Scene, paper_scene
from oscar_kit.sensors import (
    HAND_RADIUS_M,
    SENSOR_DIRECTIONS,
    SENSOR_NAMES,
    SENSOR_RANGE_M,
    ProximitySensors,
)
from oscar_kit.task import Episode
from oscar_kit.viz._meshcat import Animation, meshcat, mg, mtf
from oscar_kit.viz.base import BaseViewer
from oscar_kit.viz.episodes import check_episode_robot
from oscar_kit.viz.server import DEFAULT_TIMEOUT_S, MeshcatConnection, MeshcatServer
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
    LegendEntry,
    legend_html,
    legend_text,
    legend_title,
    rgba_to_int,
)

FloatArray = npt.NDArray[np.float64]

#: Radius of the target marker [m].
TARGET_RADIUS_M = 0.03
#: Radius of a trail dot [m].
TRAIL_RADIUS_M = 0.012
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
#: Default vertical field of view of the camera [deg].
DEFAULT_FOV_DEG = 45.0

# meshcat cylinders are along their local y axis, URDF cylinders along z.
_Y_TO_Z = mtf.rotation_matrix(math.pi / 2.0, [1.0, 0.0, 0.0])


@dataclass(frozen=True)
class Camera:
    """A fixed perspective camera.

    Attributes:
        position: Camera position in the world frame [m].
        target: The point it looks at [m]; world z is up in the image.
        fov_deg: Vertical field of view [deg].
    """

    position: tuple[float, float, float]
    target: tuple[float, float, float]
    fov_deg: float = DEFAULT_FOV_DEG

    def project(self, points: npt.ArrayLike, width: int, height: int) -> FloatArray:
        """Pixel coordinates (column, row) of world points [m] in a ``width`` x ``height`` image.

        The pinhole model of three.js's ``PerspectiveCamera`` looking at ``target`` with world
        z up; points behind the camera come out as NaN.
        """
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        eye, at = np.array(self.position), np.array(self.target)
        forward = (at - eye) / np.linalg.norm(at - eye)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        rel = p - eye
        depth = rel @ forward
        focal = 0.5 * height / math.tan(math.radians(self.fov_deg) / 2.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            col = 0.5 * width + focal * (rel @ right) / depth
            row = 0.5 * height - focal * (rel @ up) / depth
        out = np.stack([col, row], axis=1)
        out[depth <= 0] = np.nan
        return out


def _rotation_y_to(direction: FloatArray) -> FloatArray:
    """A rotation taking the local y axis to the unit vector ``direction``."""
    y = np.array([0.0, 1.0, 0.0])
    c = float(np.dot(y, direction))
    if c > 1.0 - 1e-12:
        return np.eye(4)
    if c < -1.0 + 1e-12:
        return np.asarray(mtf.rotation_matrix(math.pi, [0.0, 0.0, 1.0]))
    return np.asarray(mtf.rotation_matrix(math.acos(c), np.cross(y, direction)))


def _material(color: int, opacity: float = 1.0) -> Any:
    """A matte Phong material (per-pixel lighting keeps cylinders free of banding)."""
    return mg.MeshPhongMaterial(color=color, opacity=opacity, shininess=8.0)


def _translation(p: npt.ArrayLike) -> FloatArray:
    return np.asarray(mtf.translation_matrix(np.asarray(p, dtype=np.float64)))


class MeshcatViewer(BaseViewer):
    """A meshcat viewer of the OSCAR-6 arm in a scene.

    Args:
        robot: The arm (the default OSCAR-6 if omitted).
        scene: Obstacles and floor; if omitted, taken from the first played episode's paper
            placement (or none).
        zmq_url: Attach to the meshcat server listening there (it is left running on close);
            if omitted, start a server on 127.0.0.1 that :meth:`close` stops.
        prefix: Root path of everything this viewer draws in the meshcat tree.
        show_sensors: Draw the six sensor rays of the first arm.
        show_collision: Draw the first arm's collision geometry as translucent shells.
        show_floor: Draw the floor.
        timeout_s: Longest wait for the server to start or answer [s].
        quiet: Do not print the page URL and colour key.

    Raises:
        ViewerError: The server did not start or does not answer.
    """

    def __init__(
        self,
        robot: Oscar6 | None = None,
        scene: Scene | None = None,
        *,
        zmq_url: str | None = None,
        prefix: str = "oscar",
        show_sensors: bool = False,
        show_collision: bool = False,
        show_floor: bool = True,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        quiet: bool = False,
    ) -> None:
        super().__init__(robot, None)
        if not prefix or "/" in prefix:
            raise InvalidArgument(f"prefix must be a non-empty name without '/', got {prefix!r}")
        self.prefix = prefix
        self.show_sensors = bool(show_sensors)
        self.show_collision = bool(show_collision)
        self.show_floor = bool(show_floor)
        self.quiet = bool(quiet)
        self._server: MeshcatServer | None = None
        self._conn: MeshcatConnection | None = None
        if zmq_url is None:
            self._server = MeshcatServer(timeout_s=timeout_s)
            zmq_url = self._server.zmq_url
        try:
            self._conn = MeshcatConnection(zmq_url, timeout_s=timeout_s)
            self.vis: Any = meshcat.Visualizer(window=self._conn)
            self.camera: Camera | None = None
            self._camera_fixed = False
            self._title = "oscar_kit viewer"
            self._legend: list[LegendEntry] = []
            self._animated = False
            self._arms: dict[int, ArmStyle] = {}
            self._setup_page()
            # Attached to a server that showed something before: start from a clean slate.
            self.vis[self.prefix].delete()
            self.vis.set_animation(Animation(), play=False)
            if scene is not None:
                self.set_scene(scene)
            else:
                self._draw_floor()
                self._auto_camera()
        except BaseException:
            self.close()
            raise
        if not self.quiet:
            print(f"meshcat viewer: {self.url}", flush=True)

    # ------------------------------------------------------------------ plumbing
    @property
    def url(self) -> str:
        """The live page's URL."""
        return self._connection().web_url

    @property
    def zmq_url(self) -> str:
        """The server's command socket."""
        return self._connection().zmq_url

    @property
    def server_pid(self) -> int | None:
        """Pid of the server this viewer started (``None`` when attached to another one)."""
        return None if self._server is None else self._server.pid

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._conn is None

    def _connection(self) -> MeshcatConnection:
        if self._conn is None:
            raise ViewerError("this viewer is closed; create a new MeshcatViewer")
        return self._conn

    def _node(self, path: str) -> Any:
        self._connection()
        return self.vis[f"{self.prefix}/{path}"]

    def close(self) -> None:
        """Close the connection and stop the server this viewer started; idempotent."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._server is not None:
            self._server.stop()

    # ------------------------------------------------------------------ static scene
    def _setup_page(self) -> None:
        self.vis["/Grid"].set_property("visible", False)
        self.vis["/Axes"].set_property("visible", False)
        self.vis["/Background"].set_property("top_color", list(BACKGROUND_TOP))
        self.vis["/Background"].set_property("bottom_color", list(BACKGROUND_BOTTOM))

    def _draw_floor(self) -> None:
        node = self._node("floor")
        node.delete()
        if not self.show_floor or (self.scene is not None and not self.scene.floor):
            return
        w = FLOOR_HALF_WIDTH_M
        node["plane"].set_object(mg.Box([2 * w, 2 * w, 0.01]), _material(FLOOR_COLOR))
        node["plane"].set_transform(_translation([0.0, 0.0, -0.005]))
        ticks = np.arange(-w, w + 1e-9, FLOOR_GRID_M)
        segments = []
        for t in ticks:
            segments += [[t, -w, 0.0], [t, w, 0.0], [-w, t, 0.0], [w, t, 0.0]]
        points = np.asarray(segments, dtype=np.float32).T
        points[2] += 0.001  # just above the plane, so the lines do not flicker
        node["grid"].set_object(
            mg.LineSegments(mg.PointsGeometry(points), mg.LineBasicMaterial(color=FLOOR_LINE_COLOR))
        )

    def set_scene(self, scene: Scene) -> None:
        """Draw ``scene``'s floor and obstacles instead of the current ones."""
        if not isinstance(scene, Scene):
            raise InvalidArgument(f"scene must be an oscar_kit Scene, got {type(scene).__name__}")
        self.scene = scene
        self._draw_floor()
        node = self._node("obstacles")
        node.delete()
        for obstacle in scene.obstacles:
            geometry, pose = self._obstacle_geometry(obstacle)
            item = node[obstacle.name]
            item["solid"].set_object(geometry, _material(OBSTACLE_COLOR))
            item["solid"].set_transform(pose)
            hit = item["contact"]
            hit["wire"].set_object(
                geometry, mg.MeshBasicMaterial(color=CONTACT_COLOR, wireframe=True)
            )
            hit["wire"].set_transform(pose)
            hit.set_property("visible", False)
        self._auto_camera()

    @staticmethod
    def _obstacle_geometry(obstacle: Obstacle) -> tuple[Any, FloatArray]:
        if obstacle.pose is not None and obstacle.extents is not None:
            return mg.Box([float(e) for e in obstacle.extents]), np.array(obstacle.pose)
        mesh = obstacle.mesh
        # One vertex per face corner: flat shading, as a solid's faces should look.
        vertices = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]
        faces = np.arange(vertices.shape[0] * 3).reshape(-1, 3)
        return mg.TriangularMeshGeometry(vertices.reshape(-1, 3), faces), np.eye(4)

    # ------------------------------------------------------------------ camera
    def set_camera(
        self,
        position: npt.ArrayLike,
        target: npt.ArrayLike,
        fov_deg: float = DEFAULT_FOV_DEG,
    ) -> Camera:
        """Fix the camera at ``position`` [m] looking at ``target`` [m] (world z up).

        Raises:
            InvalidArgument: Non-finite points, coincident points, or a field of view outside
                (0°, 180°).
        """
        eye = np.asarray(position, dtype=np.float64)
        at = np.asarray(target, dtype=np.float64)
        if eye.shape != (3,) or at.shape != (3,) or not np.all(np.isfinite([*eye, *at])):
            raise InvalidArgument("camera position and target must be 3 finite numbers [m] each")
        offset = eye - at
        if np.linalg.norm(offset) < 1e-6:
            raise InvalidArgument("camera position and target must differ")
        if np.linalg.norm(offset[:2]) < 1e-6:
            raise InvalidArgument("the camera must not look straight up or down (z is up)")
        if not 0.0 < fov_deg < 180.0:
            raise InvalidArgument(f"fov_deg must be in (0, 180) [deg], got {fov_deg!r}")
        camera = Camera(
            (float(eye[0]), float(eye[1]), float(eye[2])),
            (float(at[0]), float(at[1]), float(at[2])),
            float(fov_deg),
        )
        self._set_camera(camera)
        self._camera_fixed = True
        return camera

    def _set_camera(self, camera: Camera) -> None:
        eye, at = np.array(camera.position), np.array(camera.target)
        dx, dy, dz = eye - at
        # meshcat's orbit controls always look at the three.js origin and cannot be re-aimed
        # by a command, so the drawing is shifted to put the camera's target there.
        self.vis[self.prefix].set_transform(_translation(-at))
        self.vis["/Cameras/default"].set_transform(np.eye(4))
        # The camera node lives in meshcat's y-up frame: world (x, y, z) is (x, z, -y) there.
        cam = self.vis["/Cameras/default/rotated/<object>"]
        cam.set_property("position", [float(dx), float(dz), float(-dy)])
        cam.set_property("fov", float(camera.fov_deg))
        self.camera = camera

    def _auto_camera(
        self,
        points_of_interest: Sequence[FloatArray] = (),
        also_in_view: Sequence[FloatArray] = (),
    ) -> None:
        """Frame the scene and the given points with the least occluded view (unless fixed)."""
        if self._camera_fixed:
            return
        self._set_camera(auto_camera(self.scene, points_of_interest, also_in_view=also_in_view))

    # ------------------------------------------------------------------ arms
    def _shape_geometry(self, shape: LinkShape) -> tuple[Any, FloatArray]:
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

    def _shapes_by_link(self, shapes: Sequence[LinkShape]) -> dict[str, list[LinkShape]]:
        out: dict[str, list[LinkShape]] = {}
        for shape in shapes:
            out.setdefault(shape.link, []).append(shape)
        return out

    def _draw_links(
        self,
        node: Any,
        style: ArmStyle,
        *,
        collision: bool = False,
        contact_links: Sequence[str] = (),
        solid_links: Sequence[str] | None = None,
        skip_root: bool = False,
    ) -> None:
        """Draw the arm's link groups under ``node`` (poses are set separately).

        ``contact_links`` get a hidden red overlay (shown at a refused move); when
        ``solid_links`` is given, only those links are drawn (in red, for the blocked ghost).
        ``skip_root`` leaves out the root link, which never moves (a ghost's would only cover
        the solid arm's).
        """
        visuals = self._shapes_by_link(self.robot.visual_shapes)
        collisions = self._shapes_by_link(self.robot.collision_shapes) if collision else {}
        for link in self.robot.link_names:
            if skip_root and self.robot.parent_link(link) is None:
                continue
            group = node[link]
            for j, shape in enumerate(visuals.get(link, [])):
                geometry, pose = self._shape_geometry(shape)
                if solid_links is not None:
                    # The blocked ghost: the touching links in red; the whole arm, faint, only
                    # when nothing was touched (a joint-limit refusal).
                    if solid_links and link not in solid_links:
                        continue
                    material = _material(CONTACT_COLOR, 0.85 if solid_links else 0.25)
                else:
                    color = style.color
                    alpha = 1.0
                    if color is None:
                        color = rgba_to_int(shape.rgba) if shape.rgba else 0xAAAAAA
                        alpha = shape.rgba[3] if shape.rgba else 1.0
                    material = _material(color, style.opacity * alpha)
                group["visual"][str(j)].set_object(geometry, material)
                group["visual"][str(j)].set_transform(pose)
                if link in contact_links:
                    scaled = pose @ np.diag([CONTACT_SCALE] * 3 + [1.0])
                    hit = group["contact"]
                    hit[str(j)].set_object(geometry, _material(CONTACT_COLOR))
                    hit[str(j)].set_transform(scaled)
            if link in contact_links:
                group["contact"].set_property("visible", False)
            for j, shape in enumerate(collisions.get(link, [])):
                geometry, pose = self._shape_geometry(shape)
                material = _material(COLLISION_GEOMETRY_COLOR, 0.3)
                group["collision"][str(j)].set_object(geometry, material)
                group["collision"][str(j)].set_transform(pose)

    def _draw_sensors(self, node: Any) -> None:
        for name, direction in zip(SENSOR_NAMES, SENSOR_DIRECTIONS, strict=True):
            ray = node[name]
            ray.set_transform(_translation(HAND_RADIUS_M * direction) @ _rotation_y_to(direction))
            beam = ray["beam"]
            beam["line"].set_object(
                mg.Cylinder(1.0, radius=SENSOR_RAY_RADIUS_M),
                mg.MeshBasicMaterial(color=SENSOR_COLOR),
            )
            beam["line"].set_transform(_translation([0.0, 0.5, 0.0]))
            ray["tip"].set_object(
                mg.Sphere(2 * SENSOR_RAY_RADIUS_M), mg.MeshBasicMaterial(color=CONTACT_COLOR)
            )

    def _sensor_model(self) -> ProximitySensors:
        scene = self.scene if self.scene is not None else Scene([], floor=self.show_floor)
        return ProximitySensors(scene)

    def _set_arm_pose(self, arm: int, q: FloatArray) -> None:
        links = self._node(f"arms/{arm}/links")
        for link, pose in self.robot.link_transforms(q).items():
            links[link].set_transform(pose)
        if self.show_sensors and arm == 0:
            hand = self.robot.hand_position(q)
            readings = self._sensor_model().read_m(hand)
            sensors = self._node(f"arms/{arm}/sensors")
            sensors.set_transform(_translation(hand))
            for name, reading in zip(SENSOR_NAMES, readings, strict=True):
                length = max(float(reading), 1e-4)
                sensors[name]["beam"].set_property("scale", [1.0, length, 1.0])
                sensors[name]["tip"].set_transform(_translation([0.0, length, 0.0]))
                sensors[name]["tip"].set_property("visible", bool(reading < _IN_RANGE_M))

    def _clear_dynamic(self) -> None:
        """Remove arms, targets and any animation (the static scene stays)."""
        if self._animated:
            self.vis.set_animation(Animation(), play=False)
            self._animated = False
        self._node("arms").delete()
        self._node("targets").delete()
        self._arms.clear()

    def _ensure_arm(self, arm: int, style: ArmStyle, contact_links: Sequence[str] = ()) -> None:
        if arm in self._arms and not contact_links:
            return
        node = self._node(f"arms/{arm}")
        node.delete()
        self._draw_links(
            node["links"],
            style,
            collision=self.show_collision and arm == 0,
            contact_links=contact_links,
            skip_root=arm > 0,
        )
        if self.show_sensors and arm == 0:
            self._draw_sensors(node["sensors"])
        self._arms[arm] = style

    # ------------------------------------------------------------------ display
    def display(self, q: npt.ArrayLike, *, arm: int = 0, color: str | int | None = None) -> None:
        """Show arm ``arm`` (0 = the solid one) at configuration ``q`` [rad].

        Args:
            q: Joint configuration, shape (nq,) [rad].
            arm: Which arm (0 solid; 1, 2, ... ghosts as in :meth:`play`).
            color: Colour of that arm (name, ``"#rrggbb"`` or integer); default per index.

        Raises:
            InvalidConfiguration: ``q`` has the wrong shape or is not finite.
        """
        q_arr = self.robot.validate_q(q)
        if isinstance(arm, bool) or not isinstance(arm, int) or arm < 0:
            raise InvalidArgument(f"arm must be an integer >= 0, got {arm!r}")
        style = ArmStyle.for_index(arm, color)
        if self._animated:
            self._clear_dynamic()
            self._legend = []
        if self._arms.get(arm) not in (None, style):
            self._arms.pop(arm)
        self._ensure_arm(arm, style)
        self._set_arm_pose(arm, q_arr)
        if not self._legend:
            self._legend = [LegendEntry(f"arm {arm}", style.key_color, ghost=style.opacity < 1)]

    def show(self, q: npt.ArrayLike, *, arm: int = 0, color: str | int | None = None) -> None:
        """Alias of :meth:`display`."""
        self.display(q, arm=arm, color=color)

    def show_target(self, target: npt.ArrayLike, index: int = 0) -> None:
        """Draw a target marker at ``target`` [m]."""
        t = np.asarray(target, dtype=np.float64)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise InvalidArgument(f"target must be 3 finite numbers [m], got {target!r}")
        node = self._node(f"targets/{index}")
        node.set_object(mg.Sphere(TARGET_RADIUS_M), _material(TARGET_COLOR))
        node.set_transform(_translation(t))

    # ------------------------------------------------------------------ animation
    def _scene_for(self, episodes: Sequence[Episode]) -> None:
        placements = {e.placement for e in episodes if e.placement is not None}
        if len(placements) > 1:
            raise InvalidArgument(
                f"episodes shown together must share one placement, got {sorted(placements)}"
            )
        if not placements:
            return
        (k,) = placements
        if self.scene is None:
            self.set_scene(paper_scene(k))
        elif self.scene.placement is not None and self.scene.placement != k:
            raise InvalidArgument(
                f"the episodes are from placement {k} but the viewer shows placement "
                f"{self.scene.placement}; call set_scene(paper_scene({k})) first"
            )

    def play(
        self,
        episodes: Episode | Sequence[Episode],
        *,
        labels: Sequence[str] | None = None,
        colors: Sequence[str | int | None] | None = None,
        move_duration_s: float = 0.25,
        hold_s: float = 1.0,
        repetitions: int = 1,
        autoplay: bool = True,
        title: str | None = None,
    ) -> float:
        """Animate one or more episodes of the same trial together; return the duration [s].

        Args:
            episodes: An episode or several (e.g. DLS and an evolved network on one trial). The
                first arm is solid in its URDF colours, the others ghosted in other colours.
            labels: One legend label per episode (default ``"episode i"``).
            colors: One colour per episode: a name, ``"#rrggbb"``, an integer or ``None``.
            move_duration_s: Time of one move in the animation [s].
            hold_s: Time the final state stays before the animation ends or repeats [s].
            repetitions: How many times the animation plays.
            autoplay: Start playing at once (else use meshcat's Animation controls).
            title: Title of the colour key and the saved page.

        Raises:
            InvalidArgument: No episodes, mismatched label/colour counts, bad timing, or
                episodes from different placements.
            RobotMismatch: An episode was recorded for another robot.
            UnknownName: An unknown colour name.
        """
        eps = [episodes] if isinstance(episodes, Episode) else list(episodes)
        if not eps or not all(isinstance(e, Episode) for e in eps):
            raise InvalidArgument("play needs one or more oscar_kit Episodes")
        for e in eps:
            check_episode_robot(self.robot, e)
        names = [f"episode {i}" for i in range(len(eps))] if labels is None else list(labels)
        chosen = [None] * len(eps) if colors is None else list(colors)
        if len(names) != len(eps) or len(chosen) != len(eps):
            raise InvalidArgument(
                f"give one label and one colour per episode ({len(eps)}); got "
                f"{len(names)} labels and {len(chosen)} colours"
            )
        if not (math.isfinite(move_duration_s) and move_duration_s > 0):
            raise InvalidArgument(f"move_duration_s must be > 0 [s], got {move_duration_s!r}")
        if not (math.isfinite(hold_s) and hold_s >= 0):
            raise InvalidArgument(f"hold_s must be >= 0 [s], got {hold_s!r}")
        if isinstance(repetitions, bool) or not isinstance(repetitions, int) or repetitions < 1:
            raise InvalidArgument(f"repetitions must be an integer >= 1, got {repetitions!r}")
        styles = [ArmStyle.for_index(i, c) for i, c in enumerate(chosen)]
        self._scene_for(eps)
        self._clear_dynamic()

        fps = 1.0 / move_duration_s
        refused = [e.blocked_q is not None and e.outcome in ("collision", "illegal") for e in eps]
        last = max(e.moves + int(r) for e, r in zip(eps, refused, strict=True))
        end = last + hold_s * fps
        anim = Animation(default_framerate=fps)
        root = f"{self.prefix}"
        sensors = self._sensor_model() if self.show_sensors else None

        def at(frame: float, path: str) -> Any:
            return anim.at_frame(self.vis, frame)[f"{root}/{path}"]

        targets: list[FloatArray] = []
        for e in eps:
            if not any(np.allclose(e.target, t) for t in targets):
                targets.append(np.asarray(e.target, dtype=np.float64))
        for i, t in enumerate(targets):
            self.show_target(t, i)

        legend: list[LegendEntry] = []
        for i, (ep, style, label, was_refused) in enumerate(
            zip(eps, styles, names, refused, strict=True)
        ):
            contact_links: list[str] = []
            if was_refused:
                for c in ep.contacts:
                    contact_links.append(c.body)
                    if c.kind == "self":
                        contact_links.append(c.other)
            self._ensure_arm(i, style, contact_links)
            frames: list[float] = [*range(ep.moves + 1), end]
            qs = [*ep.q, ep.q[-1]]
            for frame, q in zip(frames, qs, strict=True):
                poses = self.robot.link_transforms(q)
                for link in self.robot.link_names:
                    at(frame, f"arms/{i}/links/{link}").set_transform(poses[link])
            self._set_arm_pose(i, ep.q[0])
            self._draw_trail(i, ep, style, at, end)
            if sensors is not None and i == 0:
                self._animate_sensors(ep, sensors, frames, at)
            if was_refused and ep.blocked_q is not None:
                self._draw_refused(i, ep, contact_links, ep.moves + 1, end, at)
            legend.append(LegendEntry(label, style.key_color, _episode_detail(ep), i > 0))

        legend.append(LegendEntry("target", TARGET_COLOR))
        if self.scene is not None and self.scene.obstacles:
            legend.append(LegendEntry("obstacle", OBSTACLE_COLOR))
        if any(refused):
            legend.append(LegendEntry("contact at the refused move", CONTACT_COLOR))
        if self.show_sensors:
            legend.append(LegendEntry("sensor rays (first arm)", SENSOR_COLOR))
        if self.show_collision:
            legend.append(LegendEntry("collision geometry", COLLISION_GEOMETRY_COLOR, ghost=True))
        self._legend = legend
        placement = next((e.placement for e in eps if e.placement is not None), None)
        self._title = title or (
            "OSCAR-6 reach" + ("" if placement is None else f", placement {placement}")
        )
        interest = [*targets]
        joints: list[FloatArray] = []
        for e in eps:
            interest += list(np.asarray(e.hand, dtype=np.float64))
            for q in e.q:
                joints += [pose[:3, 3] for pose in self.robot.link_transforms(q).values()]
        self._auto_camera(interest, joints)
        self.vis.set_animation(anim, play=autoplay, repetitions=repetitions)
        self._animated = True
        if not self.quiet:
            print(legend_text(self._title, self._legend), flush=True)
        return end / fps

    def _draw_trail(self, arm: int, ep: Episode, style: ArmStyle, at: Any, end: float) -> None:
        trail = self._node(f"arms/{arm}/trail")
        material = _material(style.key_color, max(style.opacity, 0.6))
        for k, hand in enumerate(ep.hand):
            dot = trail[str(k)]
            dot.set_object(mg.Sphere(TRAIL_RADIUS_M), material)
            dot.set_transform(_translation(hand))
            if k > 0:
                dot.set_property("visible", False)
                at(0, f"arms/{arm}/trail/{k}").set_property("visible", "boolean", False)
                at(k, f"arms/{arm}/trail/{k}").set_property("visible", "boolean", True)
                at(end, f"arms/{arm}/trail/{k}").set_property("visible", "boolean", True)

    def _animate_sensors(
        self, ep: Episode, sensors: ProximitySensors, frames: Sequence[float], at: Any
    ) -> None:
        hands = [*ep.hand, ep.hand[-1]]
        for frame, hand in zip(frames, hands, strict=True):
            at(frame, "arms/0/sensors").set_transform(_translation(hand))
            readings = sensors.read_m(hand)
            for name, reading in zip(SENSOR_NAMES, readings, strict=True):
                length = max(float(reading), 1e-4)
                at(frame, f"arms/0/sensors/{name}/beam").set_property(
                    "scale", "vector3", [1.0, length, 1.0]
                )
                at(frame, f"arms/0/sensors/{name}/tip").set_property(
                    "position", "vector3", [0.0, length, 0.0]
                )
                at(frame, f"arms/0/sensors/{name}/tip").set_property(
                    "visible", "boolean", bool(reading < _IN_RANGE_M)
                )

    def _draw_refused(
        self,
        arm: int,
        ep: Episode,
        contact_links: Sequence[str],
        frame: float,
        end: float,
        at: Any,
    ) -> None:
        """Red contact links and a red ghost at the blocked configuration, from ``frame`` on."""
        if ep.blocked_q is None:
            return
        node = self._node(f"arms/{arm}/blocked")
        self._draw_links(node["links"], ArmStyle(), solid_links=contact_links)
        for link, pose in self.robot.link_transforms(ep.blocked_q).items():
            node["links"][link].set_transform(pose)
        paths = [f"arms/{arm}/blocked"]
        paths += [f"arms/{arm}/links/{link}/contact" for link in dict.fromkeys(contact_links)]
        if self.scene is not None:
            names = {o.name for o in self.scene.obstacles}
            paths += [
                f"obstacles/{c.other}/contact"
                for c in ep.contacts
                if c.kind == "obstacle" and c.other in names
            ]
        node.set_property("visible", False)
        for path in dict.fromkeys(paths):
            at(0, path).set_property("visible", "boolean", False)
            at(frame, path).set_property("visible", "boolean", True)
            at(max(end, frame), path).set_property("visible", "boolean", True)

    # ------------------------------------------------------------------ pages
    @property
    def legend(self) -> tuple[LegendEntry, ...]:
        """The colour key of what is shown."""
        return tuple(self._legend)

    @property
    def title(self) -> str:
        """Title of the colour key and of saved pages."""
        return self._title

    def static_html(self) -> str:
        """The scene and its animation as one self-contained HTML page (no server needed)."""
        page = self._connection().get_scene()
        title = html.escape(legend_title(self._title, self._legend))
        page = page.replace("<title>MeshCat</title>", f"<title>{title}</title>", 1)
        overlay = legend_html(self._title, self._legend)
        marker = "</body>"
        cut = page.rfind(marker)
        if cut < 0:
            raise ViewerError("meshcat returned a page without </body>; cannot add the legend")
        return page[:cut] + overlay + "\n" + page[cut:]

    def save_html(self, path: str | Path) -> Path:
        """Write :meth:`static_html` to ``path`` (parent folders are created); return it."""
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(self.static_html(), encoding="utf-8")
        return out

    def jupyter_cell(self, height: int = 480) -> Any:
        """The live viewer in a Jupyter cell (an iframe on the server's page) with the key."""
        from IPython.display import HTML

        url = html.escape(self.url, quote=True)
        return HTML(
            f"<div>{legend_html(self._title, self._legend).replace('position:absolute', '')}"
            f'<div style="height:{int(height)}px;width:100%;resize:both;overflow:hidden">'
            f'<iframe src="{url}" style="width:100%;height:100%;border:none"></iframe>'
            "</div></div>"
        )

    def render_static(self, height: int = 480) -> Any:
        """A snapshot of the scene and animation in a Jupyter cell (works with no server)."""
        from IPython.display import HTML

        srcdoc = html.escape(self.static_html(), quote=True)
        return HTML(
            f'<div style="height:{int(height)}px;width:100%;resize:both;overflow:hidden">'
            f'<iframe srcdoc="{srcdoc}" style="width:100%;height:100%;border:none"></iframe>'
            "</div>"
        )

    def __repr__(self) -> str:
        state = "closed" if self.closed else self.url
        return f"MeshcatViewer({state}, server_pid={self.server_pid})"


#: Camera headings tried by :func:`auto_camera`, relative to the obstacles' azimuth [deg], and
#: elevations [deg], in order of preference.
_VIEW_OFFSETS_DEG = (-65.0, 65.0, -40.0, 40.0, -90.0, 90.0, -120.0, 120.0)
_VIEW_ELEVATIONS_DEG = (35.0, 50.0, 65.0)


def auto_camera(
    scene: Scene | None,
    points_of_interest: Sequence[npt.ArrayLike] = (),
    fov_deg: float = DEFAULT_FOV_DEG,
    *,
    also_in_view: Sequence[npt.ArrayLike] = (),
) -> Camera:
    """A camera that frames the arm, the obstacles and the points, hiding few points.

    The camera looks at the middle of the arm's base, the obstacles and the points from the
    side of the obstacles; of a few headings and elevations it takes the first (in order of
    preference) whose lines of sight to the points cross the fewest obstacles (the first point,
    usually the target, counts five times). The distance fits them all in the field of view.

    Args:
        scene: The obstacles (may be ``None``).
        points_of_interest: World points [m] to keep in view and unoccluded, e.g. the target
            and the hand path.
        fov_deg: Vertical field of view [deg].
        also_in_view: More world points [m] to keep in view (e.g. the arm's joints).
    """
    obstacles = () if scene is None else scene.obstacles
    pois = [np.asarray(p, dtype=np.float64).reshape(3) for p in points_of_interest]
    corners = [np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.6])]
    for o in obstacles:
        corners += list(np.asarray(o.mesh.bounds, dtype=np.float64))
    corners += [np.asarray(p, dtype=np.float64).reshape(3) for p in also_in_view]
    cloud = np.array(corners + pois)
    centre = 0.5 * (cloud.min(axis=0) + cloud.max(axis=0))
    radius = float(np.max(np.linalg.norm(cloud - centre, axis=1)))
    distance = min(max(1.15 * radius / math.sin(math.radians(fov_deg) / 2.0), 1.8), 4.5)
    if obstacles:
        mid = np.mean([np.asarray(o.mesh.bounds).mean(axis=0) for o in obstacles], axis=0)
        azimuth = math.atan2(mid[1], mid[0]) if np.linalg.norm(mid[:2]) > 0.05 else 0.0
    else:
        azimuth = 0.0
    weights = np.ones(len(pois))
    if len(pois):
        weights[0] = 5.0
    samples = np.linspace(0.02, 0.98, 40)
    best: tuple[float, Camera] | None = None
    for elevation_deg in _VIEW_ELEVATIONS_DEG:
        for offset_deg in _VIEW_OFFSETS_DEG:
            view, elevation = azimuth + math.radians(offset_deg), math.radians(elevation_deg)
            direction = np.array(
                [
                    math.cos(elevation) * math.cos(view),
                    math.cos(elevation) * math.sin(view),
                    math.sin(elevation),
                ]
            )
            eye = centre + distance * direction
            score = 0.0
            if pois and obstacles:
                # Points along every line of sight, (n_points * n_samples, 3).
                lines = eye + samples[None, :, None] * (np.array(pois)[:, None, :] - eye)
                flat = lines.reshape(-1, 3)
                hidden = np.zeros(len(pois), dtype=bool)
                for o in obstacles:
                    hidden |= (o.distance(flat) <= 0.0).reshape(len(pois), -1).any(axis=1)
                score = float(weights[hidden].sum())
            camera = Camera(
                (float(eye[0]), float(eye[1]), float(eye[2])),
                (float(centre[0]), float(centre[1]), float(centre[2])),
                float(fov_deg),
            )
            if best is None or score < best[0]:
                best = (score, camera)
            if score == 0.0:
                return camera
    if best is None:  # pragma: no cover  (the candidate lists are not empty)
        raise InvalidArgument("no camera candidates")
    return best[1]


def _episode_detail(ep: Episode) -> str:
    text = f"{ep.outcome} after {ep.moves} moves, final {ep.final_distance_cm:.1f} cm"
    if ep.contacts:
        text += " (" + ", ".join(f"{c.body}-{c.other}" for c in ep.contacts) + ")"
    return text


__all__ = [
    "DEFAULT_FOV_DEG",
    "TARGET_RADIUS_M",
    "Camera",
    "MeshcatViewer",
    "auto_camera",
]
