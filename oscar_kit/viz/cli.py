"""The ``oscar-kit view`` sub-command: show one protocol trial in meshcat, live or as a page.

The trial is the design §5 test protocol's trial for test target ``--target`` and placement
``--placement`` with the start drawn from ``--seed`` (so it is the trial ``oscar-kit evaluate``
runs), or a saved episode (``--episode``). ``--compare`` runs a second controller on the same
trial and draws it as a ghost. Without ``--html`` the viewer serves the scene live on
127.0.0.1 until Ctrl-C (or, with ``--zmq-url``, sends it to a running meshcat server and exits);
with ``--html FILE`` it writes a self-contained page and exits, leaving no server running.

:func:`add_view_parser` registers the sub-command on ``oscar-kit``'s sub-parsers.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from oscar_kit.collision import check_mode
from oscar_kit.controller import Action, Controller, Observation
from oscar_kit.errors import FileFormatError, InvalidArgument, InvalidPlacement, UnknownName
from oscar_kit.reach.rules import check_joint_limits, replay_rules
from oscar_kit.robot import Oscar6
from oscar_kit.scene import Scene, paper_scene
from oscar_kit.task import Episode, ReachTask
from oscar_kit.viz.episodes import (
    is_episode_file,
    load_episode,
    load_episode_metadata,
    protocol_episode,
    save_episode,
)
from oscar_kit.viz.style import resolve_color

ControllerLike = Controller | Callable[[Observation], Action]

#: The file of an evolution run folder that holds its best network.
RUN_BEST_FILE = "best.npz"


def add_view_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``view`` on ``subparsers`` (from ``ArgumentParser.add_subparsers``); return it."""
    view = subparsers.add_parser(
        "view",
        help="show a test-protocol trial in meshcat (live, or saved as an HTML page)",
        description=(
            "Show one trial of the design §5 test protocol (or a saved episode) in meshcat: "
            "live on 127.0.0.1 until Ctrl-C, or saved with --html as a page that needs no server."
        ),
    )
    which = view.add_mutually_exclusive_group(required=True)
    which.add_argument("--controller", metavar="PATH", help="a saved ControllerNetwork (.npz)")
    which.add_argument("--baseline", metavar="NAME", help="a baseline controller, e.g. dls")
    which.add_argument(
        "--run", metavar="DIR", help=f"an evolution run folder (its {RUN_BEST_FILE})"
    )
    which.add_argument("--episode", metavar="FILE", help="replay an episode saved as .npz")
    view.add_argument(
        "--placement",
        type=int,
        default=0,
        help="paper placement 0..11, or with --scenes the index of a held-out test scene "
        "(default 0)",
    )
    view.add_argument(
        "--scenes",
        default="paper",
        metavar="NAME",
        help="paper (the 12 placements) or a generated benchmark, e.g. mixed-v1 (its held-out "
        "test scenes, as evaluate --scenes runs them)",
    )
    view.add_argument("--target", type=int, default=0, help="test target index 0..49 (default 0)")
    view.add_argument("--seed", type=int, default=0, help="seed of the protocol's starts")
    view.add_argument("--mode", default="hand", help="collision mode: hand (paper) or full_arm")
    view.add_argument(
        "--joint-limits",
        default=None,
        metavar="RULE",
        help="joint-limit rule, saturate or end (default: the rule a network was evolved "
        "under, else saturate)",
    )
    view.add_argument(
        "--compare",
        metavar="OTHER",
        help="also run OTHER on the same trial, drawn as a ghost: a baseline name, a network "
        "or episode .npz, or a run folder",
    )
    view.add_argument("--color", default=None, help="colour of the first arm (default: URDF)")
    view.add_argument("--compare-color", default=None, help="colour of the compared arm")
    view.add_argument(
        "--sensors",
        action="store_true",
        help="draw the sensor rays (the six hand sensors, or a network's sensor layout)",
    )
    view.add_argument("--collision-geometry", action="store_true", help="draw the collision shapes")
    view.add_argument(
        "--move-duration", type=float, default=0.25, help="seconds per move (default 0.25)"
    )
    view.add_argument("--html", metavar="FILE", help="save a self-contained page instead of live")
    view.add_argument("--save-episode", metavar="FILE", help="also save the episode as .npz")
    view.add_argument(
        "--zmq-url",
        metavar="URL",
        help="send to this running meshcat server instead of starting one",
    )
    view.set_defaults(func=cmd_view)
    return view


def _load_controller(kind: str, value: str, robot: Oscar6) -> tuple[ControllerLike, str]:
    """A controller and its label from ``--controller``, ``--baseline`` or ``--run``."""
    from baselines import make_baseline
    from oscar_kit.network import ControllerNetwork

    if kind == "baseline":
        return make_baseline(value, robot), value
    if kind == "run":
        folder = Path(value)
        if not folder.is_dir():
            raise FileFormatError(f"run folder not found: {value!r} (pass an evolve --out folder)")
        best = folder / RUN_BEST_FILE
        if not best.is_file():
            raise FileFormatError(
                f"{str(best)!r} does not exist: run {value!r} has not saved a best network yet "
                "(it is written once a generation has been tested)"
            )
        net = ControllerNetwork.load(best)
        return net, f"{folder.name}: {net.name}"
    net = ControllerNetwork.load(value)
    return net, net.name


def _resolve_other(other: str, robot: Oscar6) -> tuple[ControllerLike | Episode, str]:
    """What ``--compare`` names: a baseline, a network, an episode file or a run folder."""
    from baselines import BASELINES

    if other in BASELINES:
        return _load_controller("baseline", other, robot)
    path = Path(other)
    if path.is_dir():
        return _load_controller("run", other, robot)
    if path.is_file():
        if is_episode_file(path):
            return load_episode(path, robot), _episode_label(path)
        return _load_controller("controller", other, robot)
    raise UnknownName(
        "comparison",
        other,
        [*sorted(BASELINES), "a network .npz", "an episode .npz", "a run folder"],
    )


def _episode_label(path: Path) -> str:
    label = load_episode_metadata(path).get("label")
    return str(label) if label else path.stem


def _benchmark_scenes(name: str) -> list[Scene] | None:
    """The held-out test scenes of benchmark ``name`` (``None`` for the paper placements)."""
    if name == "paper":
        return None
    from oscar_kit.scene_gen import load_benchmark

    return list(load_benchmark(name).test)


def _check_float(name: str, value: float) -> float:
    if not value > 0:
        raise InvalidArgument(f"{name} must be > 0 [s], got {value!r}")
    return float(value)


def cmd_view(args: argparse.Namespace) -> int:
    """Run ``oscar-kit view``; returns the exit code (errors are raised as OscarError)."""
    from oscar_kit.viz.meshcat_viewer import MeshcatViewer

    robot = Oscar6()
    # Everything that can fail on user input is checked before a server starts.
    for color in (args.color, args.compare_color):
        if color is not None:
            resolve_color(color)
    move_duration = _check_float("--move-duration", args.move_duration)
    mode = check_mode(args.mode)
    joint_limits = None if args.joint_limits is None else check_joint_limits(args.joint_limits)
    if args.html is not None:
        from oscar_kit.files import check_output_file

        check_output_file(args.html, "--html")
    scenes, scene_name = _benchmark_scenes(args.scenes), args.scenes
    if scenes is not None and not 0 <= args.placement < len(scenes):
        raise InvalidPlacement(args.placement, len(scenes))
    episodes: list[Episode] = []
    labels: list[str] = []
    if args.episode is not None:
        first = load_episode(args.episode, robot)
        episodes.append(first)
        labels.append(_episode_label(Path(args.episode)))
        saved = load_episode_metadata(Path(args.episode))
        if saved.get("scenes", "paper") != "paper":  # an episode of a generated scene
            scene_name = str(saved["scenes"])
            scenes = _benchmark_scenes(scene_name)
            args.placement = int(saved["scene"])
    else:
        kind = "controller" if args.controller else "baseline" if args.baseline else "run"
        value = args.controller or args.baseline or args.run
        controller, label = _load_controller(kind, value, robot)
        first = protocol_episode(
            controller,
            placement=args.placement,
            target_index=args.target,
            seed=args.seed,
            mode=mode,
            robot=robot,
            joint_limits=joint_limits,
            scenes=scenes,
        )
        episodes.append(first)
        labels.append(label)
    if args.compare is not None:
        other, other_label = _resolve_other(args.compare, robot)
        if isinstance(other, Episode):
            second = other
        elif args.episode is not None:
            if scenes is not None:
                scene: Scene | None = scenes[args.placement]
            else:
                scene = paper_scene(first.placement) if first.placement is not None else None
            if scene is None:
                raise InvalidArgument("--compare with --episode needs an episode of a placement")
            task = ReachTask(robot, scene, rules=replay_rules(other, mode=first.mode))
            second = task.rollout(other, first.q[0], first.target)
        else:
            second = protocol_episode(
                other,
                placement=args.placement,
                target_index=args.target,
                seed=args.seed,
                mode=mode,
                robot=robot,
                joint_limits=joint_limits,
                scenes=scenes,
            )
        episodes.append(second)
        labels.append(other_label)
    if args.save_episode is not None:
        where = {} if scenes is None else {"scenes": scene_name, "scene": int(args.placement)}
        save_episode(args.save_episode, first, {"label": labels[0], **where})
        print(f"saved episode: {args.save_episode}")
    for label, ep in zip(labels, episodes, strict=True):
        print(
            f"{label}: {ep.outcome} after {ep.moves} moves, final distance "
            f"{ep.final_distance_cm:.1f} cm (start {ep.start_distance_cm:.1f} cm)"
        )

    live = args.html is None
    first_rules = getattr(episodes[0], "rules", None)
    with MeshcatViewer(
        robot,
        scene=None if scenes is None else scenes[args.placement],
        zmq_url=args.zmq_url,
        show_sensors=args.sensors,
        sensor_layout=None if first_rules is None else first_rules.sensors,
        show_collision=args.collision_geometry,
        quiet=not live,
    ) as viewer:
        viewer.play(
            episodes,
            labels=labels,
            colors=[args.color, args.compare_color][: len(episodes)],
            move_duration_s=move_duration,
            repetitions=1 if not live else 1000,
        )
        if not live:
            out = viewer.save_html(args.html)
            print(f"saved page: {out} ({out.stat().st_size} bytes)")
            return 0
        if args.zmq_url is not None:
            return 0  # the running server keeps showing it
        # Ctrl-C or SIGTERM at any point from here leaves the block and stops the server.
        with _sigterm_as_ctrl_c(), contextlib.suppress(KeyboardInterrupt):
            print(f"serving {viewer.url} (press Ctrl-C to stop)", flush=True)
            _wait_until_interrupted()
    return 0


@contextlib.contextmanager
def _sigterm_as_ctrl_c() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt as Ctrl-C does (main thread only)."""

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _wait_until_interrupted() -> None:
    """Block until Ctrl-C (or SIGTERM inside :func:`_sigterm_as_ctrl_c`)."""
    while True:
        time.sleep(3600.0)


__all__ = ["RUN_BEST_FILE", "add_view_parser", "cmd_view"]
