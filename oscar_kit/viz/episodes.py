"""Episodes to view: saved and loaded as ``.npz``, or re-run as one trial of the test protocol.

An episode file holds the arrays ``q`` [rad], ``hand`` [m], ``target`` [m] and, for a refused
move, ``blocked_q`` [rad], plus every other field of :class:`~oscar_kit.task.Episode` and free
metadata (e.g. the controller's label) as one JSON string. It is read with
``allow_pickle=False``.

:func:`protocol_episode` runs exactly the trial that the design §5 test protocol
(:func:`oscar_kit.evaluation.protocol_trials`) runs for a (target, placement) pair and seed.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import MODES, Contact, Mode
from oscar_kit.controller import Action, Controller, Observation
from oscar_kit.errors import (
    FileFormatError,
    InvalidArgument,
    InvalidPlacement,
    InvalidTarget,
    OscarError,
    RobotMismatch,
)
from oscar_kit.reach.rules import ReachRules, check_full_step_at, replay_rules
from oscar_kit.robot import Oscar6
from oscar_kit.scene import Scene, paper_scene
from oscar_kit.targets import paper_targets
from oscar_kit.task import (
    MAX_MOVES,
    OUTCOMES,
    Episode,
    JointLimitRule,
    ReachTask,
    check_joint_limits,
)
from oscar_kit.world.layout import get_layout

FloatArray = npt.NDArray[np.float64]

EPISODE_FORMAT = "oscar_kit.Episode"
EPISODE_FORMAT_VERSION = 1
_CONTACT_KINDS = ("obstacle", "floor", "self")


def save_episode(
    path: str | Path, episode: Episode, metadata: Mapping[str, Any] | None = None
) -> Path:
    """Write ``episode`` as ``.npz`` (no pickles); return the path written.

    Args:
        path: File to write (replaced atomically if it exists).
        episode: The episode.
        metadata: Extra JSON-serialisable data, e.g. ``{"label": "dls"}``.

    Raises:
        InvalidArgument: ``metadata`` is not JSON-serialisable.
    """
    path = Path(path)
    meta = {
        "outcome": episode.outcome,
        "score": float(episode.score),
        "start_distance_cm": float(episode.start_distance_cm),
        "final_distance_cm": float(episode.final_distance_cm),
        "mode": episode.mode,
        "placement": None if episode.placement is None else int(episode.placement),
        "contacts": [[c.body, c.other, c.kind] for c in episode.contacts],
        "robot_name": episode.robot_name,
        "step_limit_deg": float(episode.step_limit_deg),
        "joint_limits": episode.joint_limits,
        "max_moves": int(episode.max_moves),
        "sensors": episode.sensors.to_dict(),
        **({"full_step_at": f} if (f := float(episode.full_step_at)) != 1.0 else {}),
        "metadata": dict(metadata or {}),
    }
    try:
        meta_json = json.dumps(meta, sort_keys=True, allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise InvalidArgument(f"episode metadata must be JSON-serialisable: {exc}") from exc
    arrays: dict[str, Any] = {
        "format": np.array(EPISODE_FORMAT),
        "version": np.int64(EPISODE_FORMAT_VERSION),
        "q": np.asarray(episode.q, dtype=np.float64),
        "hand": np.asarray(episode.hand, dtype=np.float64),
        "target": np.asarray(episode.target, dtype=np.float64),
        "meta": np.array(meta_json),
    }
    if episode.blocked_q is not None:
        arrays["blocked_q"] = np.asarray(episode.blocked_q, dtype=np.float64)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)
    return path


def _read(path: str | Path) -> tuple[dict[str, FloatArray], dict[str, Any]]:
    from oscar_kit.files import read_npz, read_npz_meta

    data = read_npz(path, "episode file")
    if "format" not in data or str(data["format"]) != EPISODE_FORMAT:
        raise FileFormatError(
            f"{str(path)!r} is not a saved {EPISODE_FORMAT} (save one with save_episode)"
        )
    try:
        version = int(data["version"])
        arrays = {k: np.array(data[k], dtype=np.float64) for k in ("q", "hand", "target")}
        if "blocked_q" in data:
            arrays["blocked_q"] = np.array(data["blocked_q"], dtype=np.float64)
    except (ValueError, KeyError, TypeError) as exc:
        raise FileFormatError(f"cannot read episode file {str(path)!r}: {exc!r}") from exc
    if version != EPISODE_FORMAT_VERSION:
        raise FileFormatError(
            f"{str(path)!r} has episode format version {version}; this oscar_kit reads "
            f"version {EPISODE_FORMAT_VERSION}"
        )
    return arrays, read_npz_meta(data, path, "episode file")


def load_episode(path: str | Path, robot: Oscar6 | None = None) -> Episode:
    """Read an episode written by :func:`save_episode`.

    Args:
        path: The ``.npz`` file.
        robot: If given, check that the episode was recorded for this robot.

    Raises:
        FileFormatError: The file is missing, not an episode file, or inconsistent.
        RobotMismatch: ``robot`` is given and the episode is from another robot.
    """
    arrays, meta = _read(path)
    where = f"episode file {str(path)!r}"
    try:
        q, hand, target = arrays["q"], arrays["hand"], arrays["target"]
        if q.ndim != 2 or len(q) == 0 or hand.shape != (len(q), 3) or target.shape != (3,):
            raise FileFormatError(
                f"{where}: q must be (moves + 1, nq), hand (moves + 1, 3) and target (3,); "
                f"got {q.shape}, {hand.shape}, {target.shape}"
            )
        if not (
            np.all(np.isfinite(q)) and np.all(np.isfinite(hand)) and np.all(np.isfinite(target))
        ):
            raise FileFormatError(f"{where}: q, hand and target must be finite")
        outcome, mode = meta["outcome"], meta["mode"]
        if outcome not in OUTCOMES or mode not in MODES:
            raise FileFormatError(
                f"{where}: outcome {outcome!r} / mode {mode!r} not among {OUTCOMES} / {MODES}"
            )
        contacts = []
        for body, other, kind in meta["contacts"]:
            if kind not in _CONTACT_KINDS:
                raise FileFormatError(f"{where}: contact kind {kind!r} not among {_CONTACT_KINDS}")
            contacts.append(Contact(str(body), str(other), kind))
        blocked = arrays.get("blocked_q")
        if blocked is not None and blocked.shape != (q.shape[1],):
            raise FileFormatError(f"{where}: blocked_q must have shape ({q.shape[1]},)")
        placement = meta["placement"]
        episode = Episode(
            q=q,
            hand=hand,
            target=target,
            outcome=outcome,
            score=float(meta["score"]),
            start_distance_cm=float(meta["start_distance_cm"]),
            final_distance_cm=float(meta["final_distance_cm"]),
            mode=mode,
            placement=None if placement is None else int(placement),
            blocked_q=blocked,
            contacts=tuple(contacts),
            robot_name=str(meta["robot_name"]),
            step_limit_deg=float(meta["step_limit_deg"]),
            # Episode files written before the rule was recorded ran under "end".
            joint_limits=check_joint_limits(meta.get("joint_limits", "end")),
            max_moves=int(meta.get("max_moves", MAX_MOVES)),
            sensors=get_layout(meta.get("sensors")),
            full_step_at=check_full_step_at(meta.get("full_step_at", 1.0)),
        )
    except OscarError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise FileFormatError(f"{where} is missing or has malformed fields: {exc!r}") from exc
    if robot is not None:
        check_episode_robot(robot, episode)
    return episode


def load_episode_metadata(path: str | Path) -> dict[str, Any]:
    """The free metadata saved with an episode (``{}`` if none)."""
    _, meta = _read(path)
    extra = meta.get("metadata", {})
    return dict(extra) if isinstance(extra, dict) else {}


def is_episode_file(path: str | Path) -> bool:
    """Whether ``path`` is an existing file written by :func:`save_episode`."""
    from oscar_kit.files import read_npz

    path = Path(path)
    if not path.is_file():
        return False
    try:
        data = read_npz(path, "episode file")
    except FileFormatError:
        return False
    return "format" in data and str(data["format"]) == EPISODE_FORMAT


def check_episode_robot(robot: Oscar6, episode: Episode) -> None:
    """Raise :class:`RobotMismatch` unless ``episode`` was recorded for ``robot``."""
    if episode.robot_name != robot.name:
        raise RobotMismatch(
            f"the episode was recorded for robot {episode.robot_name!r}, not for "
            f"{robot.name!r} (load the matching URDF: Oscar6(urdf_path))",
            expected=robot.name,
            got=episode.robot_name,
        )
    nq = int(np.shape(episode.q)[1]) if np.ndim(episode.q) == 2 else -1
    if nq != robot.nq:
        raise RobotMismatch(
            f"the episode has {nq} joint values per configuration; robot {robot.name!r} has "
            f"{robot.nq} joints",
            expected=robot.nq,
            got=nq,
        )


def protocol_episode(
    controller: Controller | Callable[[Observation], Action],
    *,
    placement: int,
    target_index: int,
    seed: int = 0,
    mode: Mode | None = None,
    robot: Oscar6 | None = None,
    max_moves: int | None = None,
    joint_limits: JointLimitRule | None = None,
    rules: ReachRules | None = None,
    scenes: Sequence[Scene] | None = None,
) -> Episode:
    """Run the test-protocol trial of one test target and placement.

    The start configuration is the one :func:`oscar_kit.evaluation.protocol_trials` draws for
    this (seed, target, placement), so the episode is the same as in ``evaluate(seed=seed)``.
    The rules are chosen as :func:`oscar_kit.evaluate` chooses them: ``rules``, else the ones
    the controller records (an evolved network's), else the defaults with the controller's
    step limit; the keywords change single settings.

    Args:
        controller: The controller.
        placement: Paper placement index, 0..11.
        target_index: Index into ``paper_targets().test``, 0..49.
        seed: Seed of the protocol's start configurations.
        mode: Collision mode, ``"hand"`` or ``"full_arm"``.
        robot: The arm (the default OSCAR-6 if omitted).
        max_moves: Moves per trial.
        joint_limits: The joint-limit rule.
        rules: All the trial rules as one value.
        scenes: Scenes that replace the 12 paper placements, e.g. a generated benchmark's
            held-out test scenes (``load_benchmark(name).test``); ``placement`` indexes them,
            and the trial is the one ``evaluate(scenes=scenes, seed=seed)`` runs.

    Raises:
        InvalidPlacement: ``placement`` not in 0..11 (or not an index of ``scenes``).
        InvalidTarget: ``target_index`` not in the test set.
        InvalidArgument: The target is too close to this placement's box to be a trial.
    """
    from oscar_kit.evaluation import protocol_trials

    rules = replay_rules(controller, rules, mode, None, max_moves, joint_limits)
    robot = Oscar6() if robot is None else robot
    if scenes is None:
        scene = paper_scene(placement)  # validates the placement
    else:
        if isinstance(placement, bool) or not isinstance(placement, int | np.integer):
            raise InvalidPlacement(placement, len(scenes))
        if not 0 <= placement < len(scenes):
            raise InvalidPlacement(placement, len(scenes))
        scene = scenes[int(placement)]
    k = int(placement)
    n_test = len(paper_targets().test)
    if isinstance(target_index, bool) or not isinstance(target_index, int | np.integer):
        raise InvalidTarget(target_index, n_test)
    if not 0 <= target_index < n_test:
        raise InvalidTarget(target_index, n_test)
    trials, _ = protocol_trials(robot, seed, placements=[k], scenes=[scene])
    by_target = {t.target_index: t for t in trials}
    if int(target_index) not in by_target:
        valid = ", ".join(str(i) for i in sorted(by_target))
        raise InvalidArgument(
            f"test target {target_index} is within the obstacle margin of placement {k}'s "
            f"obstacles, so the protocol has no such trial; valid targets for placement {k}: "
            f"{valid}"
        )
    trial = by_target[int(target_index)]
    task = ReachTask(robot, scene, rules=rules)
    return task.rollout(controller, trial.start_q, trial.target)


__all__ = [
    "EPISODE_FORMAT",
    "EPISODE_FORMAT_VERSION",
    "check_episode_robot",
    "is_episode_file",
    "load_episode",
    "load_episode_metadata",
    "protocol_episode",
    "save_episode",
]
