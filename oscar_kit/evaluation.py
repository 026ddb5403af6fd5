"""The test protocol of design §5: every test target × every valid placement, seeded starts.

A (target, placement) combination is valid when the target keeps the obstacle margin (hand
radius + 2 cm) from the box. Each trial's start is drawn by ``ReachTask.sample_start`` from its
own generator, ``numpy.random.default_rng([seed, target_index, placement])``, so a trial's
start does not depend on which other trials run or in what order, and the same seed gives the
same trials in both collision modes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import Mode
from oscar_kit.controller import Action, Controller, Observation
from oscar_kit.errors import InvalidArgument, InvalidPlacement, check_seed
from oscar_kit.reach.rules import ReachRules, check_sensors, replay_rules
from oscar_kit.robot import Oscar6
from oscar_kit.scene import N_PAPER_PLACEMENTS, Scene, paper_scene
from oscar_kit.targets import check_targets, paper_targets
from oscar_kit.task import (
    DEFAULT_JOINT_LIMITS,
    OUTCOMES,
    Episode,
    JointLimitRule,
    ReachTask,
    sample_starts_by_task,
)
from oscar_kit.world.layout import SensorLayout, get_layout
from oscar_kit.world.model import World

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Trial:
    """One trial of the protocol: which target, which placement, which start."""

    target_index: int
    placement: int
    target: FloatArray
    start_q: FloatArray


@dataclass(frozen=True)
class PlacementStats:
    """Per-placement summary."""

    placement: int
    n_trials: int
    pct_collision: float
    pct_within_10cm: float
    mean_final_distance_cm: float


@dataclass(frozen=True)
class Report:
    """Metrics of one evaluation (percentages in %, distances in cm).

    ``episodes`` is kept only when asked for and is not part of :meth:`to_dict`.
    """

    controller: str
    mode: str
    seed: int
    n_trials: int
    n_invalid_skipped: int
    mean_final_distance_cm: float
    median_final_distance_cm: float
    pct_within_10cm: float
    pct_within_1cm: float
    pct_collision: float
    pct_illegal: float
    pct_stopped: float
    pct_max_moves: float
    mean_moves: float
    mean_score: float
    per_placement: tuple[PlacementStats, ...]
    wall_time_s: float
    joint_limits: str = DEFAULT_JOINT_LIMITS
    episodes: tuple[Episode, ...] = field(default=(), repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """The metrics as JSON-serialisable data."""
        out = asdict(self)
        out.pop("episodes")
        out["per_placement"] = [asdict(p) for p in self.per_placement]
        return out

    def table(self) -> list[tuple[str, str]]:
        """(label, value) rows for display."""
        return [
            ("controller", self.controller),
            ("mode", self.mode),
            ("joint limits", self.joint_limits),
            ("trials", f"{self.n_trials} (skipped {self.n_invalid_skipped} invalid)"),
            ("mean final distance", f"{self.mean_final_distance_cm:.2f} cm"),
            ("median final distance", f"{self.median_final_distance_cm:.2f} cm"),
            ("within 10 cm", f"{self.pct_within_10cm:.1f} %"),
            ("within 1 cm", f"{self.pct_within_1cm:.1f} %"),
            ("collisions", f"{self.pct_collision:.1f} %"),
            ("illegal", f"{self.pct_illegal:.1f} %"),
            ("stopped / max moves", f"{self.pct_stopped:.1f} % / {self.pct_max_moves:.1f} %"),
            ("mean moves", f"{self.mean_moves:.1f}"),
            ("mean score", f"{self.mean_score:.3f}"),
            ("wall time", f"{self.wall_time_s:.2f} s"),
        ]


def _placements(placements: Iterable[int] | None) -> list[int]:
    if placements is None:
        return list(range(N_PAPER_PLACEMENTS))
    out = []
    for k in placements:
        if isinstance(k, bool) or not isinstance(k, int | np.integer):
            raise InvalidPlacement(k, N_PAPER_PLACEMENTS)
        if not 0 <= k < N_PAPER_PLACEMENTS:
            raise InvalidPlacement(k, N_PAPER_PLACEMENTS)
        out.append(int(k))
    return out


def protocol_trials(
    robot: Oscar6,
    seed: int = 0,
    targets: npt.ArrayLike | None = None,
    placements: Iterable[int] | None = None,
    scenes: Sequence[Scene] | None = None,
) -> tuple[list[Trial], int]:
    """The trials of the test protocol and the number of invalid combinations skipped."""
    check_seed(seed)
    if targets is None:
        test = paper_targets().test
    else:
        try:
            test = np.asarray(targets, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidArgument(
                f"targets must be an array of shape (n, 3) [m] of numbers: {exc}"
            ) from exc
        if test.ndim != 2 or test.shape[1:] != (3,) or len(test) == 0:
            raise InvalidArgument(
                f"targets must have shape (n, 3) [m] with n >= 1, got shape {test.shape}"
            )
        if not np.all(np.isfinite(test)):
            bad = int(np.flatnonzero(~np.isfinite(test).all(axis=1))[0])
            raise InvalidArgument(f"targets must be finite [m]; row {bad} is {test[bad].tolist()}")
        check_targets(test, "targets")
    if scenes is None:
        ks = _placements(placements)
        scene_list = [paper_scene(k) for k in ks]
    else:
        scene_list = list(scenes)
        ks = list(range(len(scene_list))) if placements is None else [int(k) for k in placements]
        if len(ks) != len(scene_list) or any(k < 0 for k in ks):
            raise InvalidArgument(
                f"give one index >= 0 per scene: {len(scene_list)} scenes, indices {ks}"
            )
    samplers = [ReachTask(robot, s, mode="full_arm") for s in scene_list]
    keys, tasks, rngs, skipped = [], [], [], 0
    for i, target in enumerate(test):
        for k, task in zip(ks, samplers, strict=True):
            if not task.valid_target(target):
                skipped += 1
                continue
            keys.append((i, k))
            tasks.append(task)
            rngs.append(np.random.default_rng([seed, i, k]))
    if not tasks:
        raise InvalidArgument(
            f"the protocol has no valid trials: {len(test)} target(s) × placements {ks} give no "
            "combination outside the obstacle margin (give targets and placements that do)"
        )
    world = World(robot, scene_list, kernel="numpy")
    starts = sample_starts_by_task(tasks, rngs, world)
    trials = [
        Trial(i, k, test[i].copy(), start.copy())
        for (i, k), start in zip(keys, starts, strict=True)
    ]
    return trials, skipped


#: How many of the training targets (the first ones) the validation protocol uses.
N_VALIDATION_TARGETS = 100


def validation_targets() -> FloatArray:
    """Targets of the validation protocol [m]: the first 100 training targets.

    The protocol's rules on these targets (every placement where valid, seeded starts) rank
    runs and networks without looking at the test set, e.g. to choose which run's networks to
    ship (:mod:`oscar_kit.reproduce`).
    """
    return paper_targets().train[:N_VALIDATION_TARGETS].copy()


def summarize_arrays(
    *,
    final_distance_cm: npt.ArrayLike,
    outcome: Sequence[str],
    moves: npt.ArrayLike,
    score: npt.ArrayLike,
    placement: Sequence[int | None],
    controller: str,
    mode: str,
    seed: int,
    skipped: int,
    wall_time_s: float,
    episodes: Sequence[Episode] = (),
    joint_limits: str = DEFAULT_JOINT_LIMITS,
) -> Report:
    """A :class:`Report` from per-trial results (one entry per trial in every argument)."""
    dist = np.asarray(final_distance_cm, dtype=np.float64)
    outcomes = np.asarray(outcome)
    places = list(placement)
    n = len(dist)

    def pct(mask: npt.ArrayLike) -> float:
        values = np.asarray(mask, dtype=bool)
        return float(100.0 * values.sum() / len(values)) if len(values) else math.nan

    per = []
    for k in sorted({p for p in places if p is not None}):
        rows = np.array([p == k for p in places])
        per.append(
            PlacementStats(
                placement=k,
                n_trials=int(rows.sum()),
                pct_collision=pct(outcomes[rows] == "collision"),
                pct_within_10cm=pct(dist[rows] < 10.0),
                mean_final_distance_cm=float(np.mean(dist[rows])),
            )
        )
    counts = {o: pct(outcomes == o) for o in OUTCOMES}
    return Report(
        controller=controller,
        mode=mode,
        seed=seed,
        n_trials=n,
        n_invalid_skipped=skipped,
        mean_final_distance_cm=float(dist.mean()) if n else math.nan,
        median_final_distance_cm=float(np.median(dist)) if n else math.nan,
        pct_within_10cm=pct(dist < 10.0),
        pct_within_1cm=pct(dist < 1.0),
        pct_collision=counts["collision"],
        pct_illegal=counts["illegal"],
        pct_stopped=counts["stopped"],
        pct_max_moves=counts["max_moves"],
        mean_moves=float(np.mean(np.asarray(moves))) if n else math.nan,
        mean_score=float(np.mean(np.asarray(score, dtype=np.float64))) if n else math.nan,
        per_placement=tuple(per),
        wall_time_s=wall_time_s,
        joint_limits=joint_limits,
        episodes=tuple(episodes),
    )


def summarize(
    episodes: Sequence[Episode],
    *,
    controller: str,
    mode: str,
    seed: int,
    skipped: int,
    wall_time_s: float,
    keep_episodes: bool = False,
    joint_limits: str = DEFAULT_JOINT_LIMITS,
) -> Report:
    """Aggregate episodes into a :class:`Report`."""
    return summarize_arrays(
        final_distance_cm=[e.final_distance_cm for e in episodes],
        outcome=[e.outcome for e in episodes],
        moves=[e.moves for e in episodes],
        score=[e.score for e in episodes],
        placement=[e.placement for e in episodes],
        controller=controller,
        mode=mode,
        seed=seed,
        skipped=skipped,
        wall_time_s=wall_time_s,
        episodes=episodes if keep_episodes else (),
        joint_limits=joint_limits,
    )


def evaluate(
    controller: Controller | Callable[[Observation], Action],
    mode: Mode | None = None,
    seed: int = 0,
    *,
    robot: Oscar6 | None = None,
    targets: npt.ArrayLike | None = None,
    placements: Iterable[int] | None = None,
    max_moves: int | None = None,
    step_limit_deg: float | None = None,
    keep_episodes: bool = False,
    progress: bool = False,
    joint_limits: JointLimitRule | None = None,
    rules: ReachRules | None = None,
    scenes: Sequence[Scene] | None = None,
    sensors: str | SensorLayout | None = None,
) -> Report:
    """Run the design §5 test protocol for ``controller``.

    The trial rules are ``rules`` if given, else the ones the controller records (an evolved
    network is replayed under the rules it was evolved with,
    :func:`~oscar_kit.reach.rules.replay_rules`), else the primary hand-mode rules with the
    controller's step limit; the single keywords change one setting each.

    Args:
        controller: A :class:`~oscar_kit.controller.Controller` (or a function of the
            observation).
        mode: Collision mode, ``"hand"`` or ``"full_arm"``.
        seed: Seed of the start configurations.
        robot: The arm (the default OSCAR-6 if omitted).
        targets: Test targets [m], shape (n, 3); the 50 paper test targets if omitted.
        placements: Placement indices; all 12 if omitted.
        max_moves: Moves per trial.
        step_limit_deg: Step limit [deg].
        keep_episodes: Keep every :class:`Episode` on the report.
        progress: Show a progress bar (stderr).
        joint_limits: The joint-limit rule, ``"saturate"`` or ``"end"``.
        rules: All the trial rules as one value.
        scenes: Scenes to run the protocol in instead of the 12 paper placements (e.g. a
            generated benchmark's, :func:`oscar_kit.scene_gen.load_benchmark`); a report's
            placement index is then the scene's index.
        sensors: The sensor layout (a name in :data:`oscar_kit.world.layout.LAYOUTS` or a
            layout); an evolved network's own if omitted. A network evolved with another
            layout is refused.
    """
    rules = replay_rules(controller, rules, mode, step_limit_deg, max_moves, joint_limits)
    if sensors is not None:
        rules = rules.replace(sensors=get_layout(sensors))
    check_sensors(controller, rules)
    robot = Oscar6() if robot is None else robot
    start = time.perf_counter()
    if scenes is None:
        ks = _placements(placements)
        scene_of = {k: paper_scene(k) for k in ks}
    else:
        given = list(scenes)
        if not given:
            raise InvalidArgument("scenes must not be empty")
        if placements is not None:
            raise InvalidArgument("give placements (paper scenes) or scenes, not both")
        ks = list(range(len(given)))
        scene_of = dict(enumerate(given))
    trials, skipped = protocol_trials(robot, seed, targets, ks, [scene_of[k] for k in ks])
    tasks = {k: ReachTask(robot, scene_of[k], rules=rules) for k in ks}
    iterator: Iterable[Trial] = trials
    if progress:
        from tqdm import tqdm

        iterator = tqdm(trials, desc=f"evaluate {rules.mode}", unit="trial", leave=False)
    episodes = [tasks[t.placement].rollout(controller, t.start_q, t.target) for t in iterator]
    name = str(getattr(controller, "name", type(controller).__name__))
    return summarize(
        episodes,
        controller=name,
        mode=rules.mode,
        seed=seed,
        skipped=skipped,
        wall_time_s=time.perf_counter() - start,
        keep_episodes=keep_episodes,
        joint_limits=rules.joint_limits,
    )


__all__ = [
    "N_VALIDATION_TARGETS",
    "PlacementStats",
    "Report",
    "Trial",
    "evaluate",
    "protocol_trials",
    "summarize",
    "summarize_arrays",
    "validation_targets",
]
