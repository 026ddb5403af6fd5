"""The meshcat animation of :meth:`~oscar_kit.viz.MeshcatViewer.play`: episodes as keyframes.

One frame is one move: move ``k`` of every episode ends at frame ``k``, and the final state
holds until the animation's last frame. Per episode the animation moves the arm's links, shows
the hand's trail a dot per move as the hand passes, for the first arm lengthens and shortens
the six sensor rays, and for a refused move shows from the frame after the last move the
links in contact in red, a red ghost of the arm where the refused move would have put it and
the touched obstacles' red wireframes. Its colour key holds each episode's outcome
(:func:`episode_detail`).

The arms, rays and highlights themselves are drawn by :mod:`oscar_kit.viz.drawing`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument
from oscar_kit.robot import Oscar6
from oscar_kit.scene import Scene
from oscar_kit.sensors import SENSOR_NAMES, ProximitySensors
from oscar_kit.task import Episode
from oscar_kit.viz._meshcat import Animation, mg
from oscar_kit.viz.drawing import (
    FloatArray,
    draw_links,
    layout_ray_pose,
    material,
    pose_links,
    sensor_ray,
    translation,
)
from oscar_kit.viz.episodes import check_episode_robot
from oscar_kit.viz.style import (
    COLLISION_GEOMETRY_COLOR,
    CONTACT_COLOR,
    OBSTACLE_COLOR,
    SENSOR_COLOR,
    TARGET_COLOR,
    ArmStyle,
    LegendEntry,
)
from oscar_kit.world.layout import SensorLayout

#: Radius of a trail dot [m].
TRAIL_RADIUS_M = 0.012


class Timeline:
    """A meshcat animation of the nodes under ``root`` of the page ``vis``, by frame.

    Args:
        vis: The meshcat visualizer the animation is for.
        root: Path of the drawing in its tree; the paths given to :meth:`at` are below it.
        fps: Frames per second (moves per second) [1/s].
    """

    def __init__(self, vis: Any, root: str, fps: float) -> None:
        self.vis = vis
        self.root = root
        self.animation = Animation(default_framerate=fps)

    def at(self, frame: float, path: str) -> Any:
        """The node ``root/path`` at ``frame``, to set its transform or properties then."""
        return self.animation.at_frame(self.vis, frame)[f"{self.root}/{path}"]

    def show_from(self, path: str, frame: float, end: float) -> None:
        """Hide ``root/path`` until ``frame``, then show it until the last frame ``end``."""
        self.at(0, path).set_property("visible", "boolean", False)
        self.at(frame, path).set_property("visible", "boolean", True)
        self.at(max(end, frame), path).set_property("visible", "boolean", True)


# ---------------------------------------------------------------------- the episodes
def play_arguments(
    robot: Oscar6,
    episodes: Episode | Sequence[Episode],
    labels: Sequence[str] | None,
    colors: Sequence[str | int | None] | None,
    move_duration_s: float,
    hold_s: float,
    repetitions: int,
) -> tuple[list[Episode], list[str], list[ArmStyle]]:
    """The episodes, their labels and their arm styles, checked as ``play`` takes them.

    Raises:
        InvalidArgument: No episodes, mismatched label/colour counts or bad timing.
        RobotMismatch: An episode was recorded for another robot.
        UnknownName: An unknown colour name.
    """
    eps = [episodes] if isinstance(episodes, Episode) else list(episodes)
    if not eps or not all(isinstance(e, Episode) for e in eps):
        raise InvalidArgument("play needs one or more oscar_kit Episodes")
    for e in eps:
        check_episode_robot(robot, e)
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
    return eps, names, [ArmStyle.for_index(i, c) for i, c in enumerate(chosen)]


def was_refused(ep: Episode) -> bool:
    """Whether the episode ended at a refused move (a collision or an illegal configuration)."""
    return ep.blocked_q is not None and ep.outcome in ("collision", "illegal")


def contact_links(ep: Episode) -> list[str]:
    """The arm's links in contact at the episode's refused move (with repeats)."""
    links: list[str] = []
    for c in ep.contacts:
        links.append(c.body)
        if c.kind == "self":
            links.append(c.other)
    return links


def distinct_targets(episodes: Sequence[Episode]) -> list[FloatArray]:
    """The episodes' targets [m], each once, in order of appearance."""
    targets: list[FloatArray] = []
    for e in episodes:
        if not any(np.allclose(e.target, t) for t in targets):
            targets.append(np.asarray(e.target, dtype=np.float64))
    return targets


def points_in_view(
    robot: Oscar6, episodes: Sequence[Episode], targets: Sequence[FloatArray]
) -> tuple[list[FloatArray], list[FloatArray]]:
    """Points [m] for the camera: the targets and hand paths, and every link origin on the way."""
    interest = [*targets]
    joints: list[FloatArray] = []
    for e in episodes:
        interest += list(np.asarray(e.hand, dtype=np.float64))
        for q in e.q:
            joints += [pose[:3, 3] for pose in robot.link_transforms(q).values()]
    return interest, joints


def episode_detail(ep: Episode) -> str:
    """The colour key's line about an episode: outcome, moves, final distance, contacts."""
    text = f"{ep.outcome} after {ep.moves} moves, final {ep.final_distance_cm:.1f} cm"
    if ep.contacts:
        text += " (" + ", ".join(f"{c.body}-{c.other}" for c in ep.contacts) + ")"
    return text


def play_title(episodes: Sequence[Episode]) -> str:
    """The default title of played episodes (with their placement, if any)."""
    placement = next((e.placement for e in episodes if e.placement is not None), None)
    return "OSCAR-6 reach" + ("" if placement is None else f", placement {placement}")


def play_legend(
    episodes: Sequence[Episode],
    labels: Sequence[str],
    styles: Sequence[ArmStyle],
    scene: Scene | None,
    *,
    sensors: bool,
    collision: bool,
) -> list[LegendEntry]:
    """The colour key of played episodes: one entry per arm, then the scene's objects."""
    legend = [
        LegendEntry(label, style.key_color, episode_detail(ep), i > 0)
        for i, (ep, label, style) in enumerate(zip(episodes, labels, styles, strict=True))
    ]
    legend.append(LegendEntry("target", TARGET_COLOR))
    if scene is not None and scene.obstacles:
        legend.append(LegendEntry("obstacle", OBSTACLE_COLOR))
    if any(was_refused(e) for e in episodes):
        legend.append(LegendEntry("contact at the refused move", CONTACT_COLOR))
    if sensors:
        legend.append(LegendEntry("sensor rays (first arm)", SENSOR_COLOR))
    if collision:
        legend.append(LegendEntry("collision geometry", COLLISION_GEOMETRY_COLOR, ghost=True))
    return legend


# ---------------------------------------------------------------------- keyframes
def animate_episode(
    timeline: Timeline,
    node: Any,
    arm: int,
    robot: Oscar6,
    scene: Scene | None,
    ep: Episode,
    style: ArmStyle,
    end: float,
    *,
    contacts: Sequence[str] = (),
    sensors: ProximitySensors | None = None,
    layout_rays: LayoutRays | None = None,
) -> None:
    """Animate episode ``ep`` as arm ``arm``, drawn at ``node`` (``root/arms/<arm>``).

    The links move to ``ep.q[k]`` at frame ``k`` and hold until ``end``; the trail is drawn
    and shown a dot at a time. ``sensors`` (for the first arm) animates its rays. For a refused
    move (:func:`was_refused`), ``contacts`` are its links in contact (drawn with highlights),
    and the highlights and the blocked ghost show from the frame after the last move.
    """
    frames: list[float] = [*range(ep.moves + 1), end]
    qs = [*ep.q, ep.q[-1]]
    for frame, q in zip(frames, qs, strict=True):
        poses = robot.link_transforms(q)
        for link in robot.link_names:
            timeline.at(frame, f"arms/{arm}/links/{link}").set_transform(poses[link])
    _animate_trail(timeline, node["trail"], arm, ep, style, end)
    if sensors is not None:
        _animate_sensors(timeline, arm, ep, sensors, frames)
    if layout_rays is not None:
        _animate_layout_rays(timeline, arm, layout_rays, qs, frames)
    if was_refused(ep):
        _animate_refused(timeline, node["blocked"], arm, robot, scene, ep, contacts, end)


def _animate_trail(
    timeline: Timeline, node: Any, arm: int, ep: Episode, style: ArmStyle, end: float
) -> None:
    look = material(style.key_color, max(style.opacity, 0.6))
    for k, hand in enumerate(ep.hand):
        dot = node[str(k)]
        dot.set_object(mg.Sphere(TRAIL_RADIUS_M), look)
        dot.set_transform(translation(hand))
        if k > 0:
            dot.set_property("visible", False)
            timeline.show_from(f"arms/{arm}/trail/{k}", k, end)


def _animate_sensors(
    timeline: Timeline,
    arm: int,
    ep: Episode,
    sensors: ProximitySensors,
    frames: Sequence[float],
) -> None:
    hands = [*ep.hand, ep.hand[-1]]
    for frame, hand in zip(frames, hands, strict=True):
        timeline.at(frame, f"arms/{arm}/sensors").set_transform(translation(hand))
        readings = sensors.read_m(hand)
        for name, reading in zip(SENSOR_NAMES, readings, strict=True):
            length, sees = sensor_ray(reading)
            ray = f"arms/{arm}/sensors/{name}"
            timeline.at(frame, f"{ray}/beam").set_property("scale", "vector3", [1.0, length, 1.0])
            timeline.at(frame, f"{ray}/tip").set_property("position", "vector3", [0.0, length, 0.0])
            timeline.at(frame, f"{ray}/tip").set_property("visible", "boolean", sees)


def _animate_layout_rays(
    timeline: Timeline,
    arm: int,
    rays: LayoutRays,
    qs: Sequence[FloatArray],
    frames: Sequence[float],
) -> None:
    """The rays of a sensor layout along the arm, re-placed and re-read at every frame."""
    for frame, q in zip(frames, qs, strict=True):
        origins, directions, readings = rays.read(q)
        for i, (o, d, r) in enumerate(zip(origins, directions, readings, strict=True)):
            path = f"arms/{arm}/layout_rays/{i}"
            timeline.at(frame, path).set_transform(layout_ray_pose(o, d))
            length, sees = max(float(r), 1e-4), bool(r < rays.range_m - 1e-9)
            timeline.at(frame, f"{path}/beam").set_property("scale", "vector3", [1.0, length, 1.0])
            timeline.at(frame, f"{path}/tip").set_property(
                "position", "vector3", [0.0, length, 0.0]
            )
            timeline.at(frame, f"{path}/tip").set_property("visible", "boolean", sees)


class LayoutRays:
    """The rays of a sensor layout on an arm in one scene: origins, directions and readings
    [m] of a configuration (the layout's own sensor model, noise-free)."""

    def __init__(self, robot: Oscar6, scene: Scene, layout: SensorLayout) -> None:
        from oscar_kit.world.model import World

        world = World(robot, [scene], kernel="numpy")
        self.layout = layout.without_noise()
        self.range_m = self.layout.range_m
        self._contacts = world.contacts("full_arm")
        self._sensors = world.layout_sensors(self.layout)

    def read(self, q: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(origins (S, 3), directions (S, 3), readings (S,))`` [m] at configuration ``q``."""
        poses = self._contacts.body_poses(np.asarray(q, dtype=np.float64)[None, :])
        origins, dirs = self._sensors.rays(poses.rotation, poses.translation, poses.half_axis)
        dist = self._sensors.distances_m(origins, dirs, np.zeros(1, dtype=np.int64), self.range_m)
        return origins[0], dirs[0], np.minimum(dist[0], self.range_m)


def _animate_refused(
    timeline: Timeline,
    node: Any,
    arm: int,
    robot: Oscar6,
    scene: Scene | None,
    ep: Episode,
    contacts: Sequence[str],
    end: float,
) -> None:
    """Red contact links and a red ghost (at ``node``) at the blocked configuration."""
    if ep.blocked_q is None:
        return
    frame = ep.moves + 1
    draw_links(node["links"], robot, ArmStyle(), solid_links=contacts)
    pose_links(node["links"], robot, ep.blocked_q)
    paths = [f"arms/{arm}/blocked"]
    paths += [f"arms/{arm}/links/{link}/contact" for link in dict.fromkeys(contacts)]
    if scene is not None:
        names = {o.name for o in scene.obstacles}
        paths += [
            f"obstacles/{c.other}/contact"
            for c in ep.contacts
            if c.kind == "obstacle" and c.other in names
        ]
    node.set_property("visible", False)
    for path in dict.fromkeys(paths):
        timeline.show_from(path, frame, end)


__all__ = [
    "TRAIL_RADIUS_M",
    "Timeline",
    "animate_episode",
    "contact_links",
    "distinct_targets",
    "episode_detail",
    "play_arguments",
    "play_legend",
    "play_title",
    "points_in_view",
    "was_refused",
]
