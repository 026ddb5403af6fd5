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

The viewer holds the connection and what is shown; the work is done by
:mod:`~oscar_kit.viz.camera` (the camera), :mod:`~oscar_kit.viz.drawing` (the scene and arms),
:mod:`~oscar_kit.viz.animation` (episodes as keyframes) and :mod:`~oscar_kit.viz.page` (pages).
Colours: :mod:`oscar_kit.viz.style`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy.typing as npt

from oscar_kit.errors import InvalidArgument, ViewerError
from oscar_kit.robot import Oscar6
from oscar_kit.scene import Scene, paper_scene
from oscar_kit.sensors import ProximitySensors
from oscar_kit.task import Episode
from oscar_kit.viz import page
from oscar_kit.viz._meshcat import Animation, meshcat

# The ``X as X`` imports re-export names defined here before the split into modules.
from oscar_kit.viz.animation import TRAIL_RADIUS_M as TRAIL_RADIUS_M
from oscar_kit.viz.animation import (
    LayoutRays,
    Timeline,
    animate_episode,
    contact_links,
    distinct_targets,
    play_arguments,
    play_legend,
    play_title,
    points_in_view,
    was_refused,
)
from oscar_kit.viz.base import BaseViewer
from oscar_kit.viz.camera import (
    DEFAULT_FOV_DEG,
    Camera,
    aim_camera,
    auto_camera,
    fixed_camera,
)
from oscar_kit.viz.drawing import CONTACT_SCALE as CONTACT_SCALE
from oscar_kit.viz.drawing import FLOOR_GRID_M as FLOOR_GRID_M
from oscar_kit.viz.drawing import FLOOR_HALF_WIDTH_M as FLOOR_HALF_WIDTH_M
from oscar_kit.viz.drawing import SENSOR_RAY_RADIUS_M as SENSOR_RAY_RADIUS_M
from oscar_kit.viz.drawing import (
    TARGET_RADIUS_M,
    FloatArray,
    draw_background,
    draw_floor,
    draw_layout_rays,
    draw_links,
    draw_obstacles,
    draw_sensors,
    draw_target,
    pose_layout_rays,
    pose_links,
    pose_sensors,
    sensor_model,
)
from oscar_kit.viz.server import DEFAULT_TIMEOUT_S, MeshcatConnection, MeshcatServer
from oscar_kit.viz.style import ArmStyle, LegendEntry, legend_text
from oscar_kit.world.layout import SensorLayout, get_layout


class MeshcatViewer(BaseViewer):
    """A meshcat viewer of the OSCAR-6 arm in a scene.

    Args:
        robot: The arm (the default OSCAR-6 if omitted).
        scene: Obstacles and floor; if omitted, taken from the first played episode's paper
            placement (or none).
        zmq_url: Attach to the meshcat server listening there (it is left running on close);
            if omitted, start a server on 127.0.0.1 that :meth:`close` stops.
        prefix: Root path of everything this viewer draws in the meshcat tree.
        show_sensors: Draw the sensor rays of the first arm: the paper's six, or those of
            ``sensor_layout``.
        sensor_layout: The layout whose rays are drawn (a name or a layout; the paper's six
            hand sensors if omitted), e.g. an evolved network's ``net.rules.sensors``.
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
        sensor_layout: SensorLayout | str | None = None,
    ) -> None:
        super().__init__(robot, None)
        if not prefix or "/" in prefix:
            raise InvalidArgument(f"prefix must be a non-empty name without '/', got {prefix!r}")
        self.prefix = prefix
        self.show_sensors = bool(show_sensors)
        #: The sensor layout whose rays ``show_sensors`` draws (the paper's six by default).
        self.sensor_layout = get_layout(sensor_layout)
        self._rays: tuple[int, LayoutRays] | None = None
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
            draw_background(self.vis)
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
    def _draw_floor(self) -> None:
        visible = self.show_floor and (self.scene is None or self.scene.floor)
        draw_floor(self._node("floor"), visible)

    def set_scene(self, scene: Scene) -> None:
        """Draw ``scene``'s floor and obstacles instead of the current ones."""
        if not isinstance(scene, Scene):
            raise InvalidArgument(f"scene must be an oscar_kit Scene, got {type(scene).__name__}")
        self.scene = scene
        self._draw_floor()
        draw_obstacles(self._node("obstacles"), scene.obstacles)
        self._auto_camera()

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
        camera = fixed_camera(position, target, fov_deg)
        self._set_camera(camera)
        self._camera_fixed = True
        return camera

    def _set_camera(self, camera: Camera) -> None:
        aim_camera(self.vis, self.prefix, camera)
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
    def _sensor_model(self) -> ProximitySensors:
        return sensor_model(self.scene, self.show_floor)

    def _layout_rays(self) -> LayoutRays | None:
        """The rays of a layout other than the paper's in the current scene, else ``None``."""
        if self.sensor_layout.without_noise().range_sensors().is_paper:
            return None
        scene = self.scene if self.scene is not None else Scene([], floor=self.show_floor)
        if self._rays is None or self._rays[0] != id(scene):
            self._rays = (id(scene), LayoutRays(self.robot, scene, self.sensor_layout))
        return self._rays[1]

    def _set_arm_pose(self, arm: int, q: FloatArray) -> None:
        pose_links(self._node(f"arms/{arm}/links"), self.robot, q)
        rays = self._layout_rays() if self.show_sensors and arm == 0 else None
        if rays is not None:
            origins, dirs, readings = rays.read(q)
            pose_layout_rays(
                self._node(f"arms/{arm}/layout_rays"), origins, dirs, readings, rays.range_m
            )
        elif self.show_sensors and arm == 0:
            hand = self.robot.hand_position(q)
            readings = self._sensor_model().read_m(hand)
            pose_sensors(self._node(f"arms/{arm}/sensors"), hand, readings)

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
        draw_links(
            node["links"],
            self.robot,
            style,
            collision=self.show_collision and arm == 0,
            contact_links=contact_links,
            skip_root=arm > 0,
        )
        if self.show_sensors and arm == 0:
            if self.sensor_layout.without_noise().range_sensors().is_paper:
                draw_sensors(node["sensors"])
            else:
                draw_layout_rays(node["layout_rays"], self.sensor_layout.n_sensors)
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
        draw_target(self._node(f"targets/{index}"), target)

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
        eps, names, styles = play_arguments(
            self.robot, episodes, labels, colors, move_duration_s, hold_s, repetitions
        )
        self._scene_for(eps)
        self._clear_dynamic()

        fps = 1.0 / move_duration_s
        last = max(e.moves + int(was_refused(e)) for e in eps)
        end = last + hold_s * fps
        timeline = Timeline(self.vis, self.prefix, fps)
        rays = self._layout_rays() if self.show_sensors else None
        sensors = self._sensor_model() if self.show_sensors and rays is None else None
        targets = distinct_targets(eps)
        for i, t in enumerate(targets):
            self.show_target(t, i)
        for i, (ep, style) in enumerate(zip(eps, styles, strict=True)):
            contacts = contact_links(ep) if was_refused(ep) else []
            self._ensure_arm(i, style, contacts)
            self._set_arm_pose(i, ep.q[0])
            animate_episode(
                timeline,
                self._node(f"arms/{i}"),
                i,
                self.robot,
                self.scene,
                ep,
                style,
                end,
                contacts=contacts,
                sensors=sensors if i == 0 else None,
                layout_rays=rays if i == 0 else None,
            )

        self._legend = play_legend(
            eps,
            names,
            styles,
            self.scene,
            sensors=self.show_sensors,
            collision=self.show_collision,
        )
        self._title = title or play_title(eps)
        interest, joints = points_in_view(self.robot, eps, targets)
        self._auto_camera(interest, joints)
        self.vis.set_animation(timeline.animation, play=autoplay, repetitions=repetitions)
        self._animated = True
        if not self.quiet:
            print(legend_text(self._title, self._legend), flush=True)
        return end / fps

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
        return page.static_html(self._connection().get_scene(), self._title, self._legend)

    def save_html(self, path: str | Path) -> Path:
        """Write :meth:`static_html` to ``path`` (parent folders are created); return it."""
        return page.save_html(self.static_html(), path)

    def jupyter_cell(self, height: int = 480) -> Any:
        """The live viewer in a Jupyter cell (an iframe on the server's page) with the key."""
        return page.jupyter_cell(self.url, self._title, self._legend, height)

    def render_static(self, height: int = 480) -> Any:
        """A snapshot of the scene and animation in a Jupyter cell (works with no server)."""
        return page.render_static(self.static_html(), height)

    def __repr__(self) -> str:
        state = "closed" if self.closed else self.url
        return f"MeshcatViewer({state}, server_pid={self.server_pid})"


__all__ = [
    "DEFAULT_FOV_DEG",
    "TARGET_RADIUS_M",
    "Camera",
    "MeshcatViewer",
    "auto_camera",
]
