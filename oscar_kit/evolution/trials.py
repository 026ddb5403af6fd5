"""The trials of an evolution run: drawing them (seeded by run, generation and stream) and running
networks on them through a rollout back-end (:class:`TrialRunner`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import Mode
from oscar_kit.controller import PRIMARY_STEP_DEG, SECONDARY_STEP_DEG
from oscar_kit.errors import (
    InvalidArgument,
)
from oscar_kit.evolution.config import EvolutionConfig
from oscar_kit.ik import ElbowArmIK
from oscar_kit.network import ControllerNetwork
from oscar_kit.reach.rules import ReachRules, same_sensors
from oscar_kit.robot import Oscar6
from oscar_kit.rollout import BatchedBackend, RolloutBackend, TrialBatch, run_secondary
from oscar_kit.scene import Scene, paper_scenes
from oscar_kit.targets import paper_targets
from oscar_kit.task import (
    ReachTask,
    sample_starts_by_task,
)
from oscar_kit.world.model import World

FloatArray = npt.NDArray[np.float64]
_STREAM_TRAIN = 2
_STREAM_TEST = 3
_STREAM_COMMON = 4
_STREAM_VALIDATION = 5
#: Candidate draws per trial of a kind after which :func:`draw_with_share` gives up (one in
#: eight natural draws has the box in the way; about one in five needs 25 moves or more).
MAX_DRAWS_PER_TRIAL = 1000


@dataclass(frozen=True, eq=False)
class TrialSet:
    """Trials as arrays: placement index, start configuration [rad], target [m]."""

    placement: npt.NDArray[np.int64]
    start_q: FloatArray
    target: FloatArray

    def __len__(self) -> int:
        return len(self.placement)


@dataclass(frozen=True, eq=False)
class Outcomes:
    """Results of a set of trials (one row per trial)."""

    score: FloatArray
    final_distance_cm: FloatArray
    outcome: npt.NDArray[np.int64]
    moves: npt.NDArray[np.int64]
    final_q: FloatArray
    start_distance_cm: FloatArray


class TrialRunner:
    """Runs networks on trials through a rollout back-end (one ``ReachTask`` per placement
    for drawing valid trials and starts).

    Args:
        robot: The arm.
        rules: The primary stage's rules (mode, moves per stage, joint-limit rule); a
            collision mode alone stands for the primary rules in that mode.
        primary: The fixed primary network for secondary-stage trials.
        backend: The rollout back-end (in-process batched rollouts if omitted).
    """

    def __init__(
        self,
        robot: Oscar6,
        rules: ReachRules | Mode,
        primary: ControllerNetwork | None = None,
        backend: RolloutBackend | None = None,
        scenes: str = "paper",
    ) -> None:
        self.robot = robot
        primary_rules = rules if isinstance(rules, ReachRules) else ReachRules.primary(rules)
        #: How the evolving networks' magnitudes decode; the fixed primary of secondary
        #: trials decodes as it records.
        self.full_step_at = primary_rules.full_step_at
        #: The layout the secondary networks read: the rules' (the primary's at a shorter range
        #: if the rules' layout :meth:`~oscar_kit.world.layout.SensorLayout.shortens` it).
        self.secondary_sensors = primary_rules.sensors
        if primary is not None:
            primary_rules = primary_rules.replace(full_step_at=primary.rules.full_step_at)
            if self.secondary_sensors.shortens(primary.layout):
                own = primary.layout
                primary_rules = primary_rules.replace(
                    sensors=self.secondary_sensors.replace(
                        name=own.name, range_m=own.range_m, read_range_m=None
                    )
                )
                self.secondary_sensors = self.secondary_sensors.reading_nearer(
                    primary_rules.sensors
                )
        self.rules = primary_rules.replace(step_limit_deg=PRIMARY_STEP_DEG)
        self.mode = self.rules.mode
        self.primary = primary
        all_scenes, n_train = run_scenes(scenes)
        #: The run's scenes: training scenes first, then held-out test scenes (for the paper's
        #: 12 placements both are the same 12).
        self.scenes = all_scenes
        #: Scene indices training and validation trials are drawn from, and test trials.
        self.train_scenes = range(n_train)
        self.test_scenes = (
            range(n_train, len(all_scenes)) if n_train < len(all_scenes) else range(n_train)
        )
        self.backend = BatchedBackend(robot, all_scenes) if backend is None else backend
        self._tasks: dict[tuple[int, float], ReachTask] = {}
        self._world: World | None = None
        self._valid: dict[tuple[int, bytes], bool] = {}

    def valid_target(self, placement: int, target: FloatArray) -> bool:
        """``task(placement, 5°).valid_target(target)``, remembered per placement and target."""
        key = (placement, np.asarray(target, dtype=np.float64).tobytes())
        if key not in self._valid:
            self._valid[key] = self.task(placement, PRIMARY_STEP_DEG).valid_target(target)
        return self._valid[key]

    def task(self, placement: int, step_limit_deg: float) -> ReachTask:
        """The (cached) task of a placement and step limit."""
        key = (placement, step_limit_deg)
        if key not in self._tasks:
            self._tasks[key] = ReachTask(
                self.robot,
                self.scenes[placement],
                rules=self.rules.replace(step_limit_deg=step_limit_deg),
            )
        return self._tasks[key]

    @property
    def world(self) -> World:
        """The arm in the 12 paper scenes (the tasks' own scene objects), for drawing starts."""
        if self._world is None:
            self._world = World(self.robot, self.scenes, kernel="numpy")
        return self._world

    def run_matrices(
        self, w_in: FloatArray, w_out: FloatArray, trials: TrialSet, stage: str
    ) -> Outcomes:
        """Network *i* (weight matrices) on trial *i*; one network broadcasts over all trials.

        Secondary networks take over where the fixed primary stopped or made its moves (a
        primary that collided or moved illegally ends the trial: design §6, as the evaluation's
        :class:`~oscar_kit.controller.TwoStageController`); their score is measured from there.
        """
        batch = TrialBatch(trials.placement, trials.start_q, trials.target)
        if stage == "secondary":
            if self.primary is None:
                raise InvalidArgument("secondary trials need the fixed primary network")
            both = run_secondary(
                self.backend,
                self.primary,
                w_in,
                w_out,
                batch,
                self.rules.replace(
                    step_limit_deg=SECONDARY_STEP_DEG,
                    full_step_at=self.full_step_at,
                    sensors=self.secondary_sensors,
                ),
                primary_rules=self.rules,
                handover="stopped",
            )
            result, moves = both.secondary, both.primary.moves + both.secondary.moves
        else:
            result = self.backend.run_rules(w_in, w_out, batch, self.rules)
            moves = result.moves
        return Outcomes(
            np.asarray(result.score, dtype=np.float64),
            np.asarray(result.final_distance_cm, dtype=np.float64),
            np.asarray(result.outcome, dtype=np.int64),
            np.asarray(moves, dtype=np.int64),
            np.asarray(result.final_q, dtype=np.float64),
            np.asarray(result.start_distance_cm, dtype=np.float64),
        )

    def run(self, networks: Sequence[ControllerNetwork], trials: TrialSet) -> Outcomes:
        """Network ``i`` on trial ``i`` (all of one stage)."""
        stages = {n.stage for n in networks}
        if len(stages) != 1:
            raise InvalidArgument(f"networks of one stage expected, got {sorted(stages)}")
        w_in = np.stack([n.w_in for n in networks])
        w_out = np.stack([n.w_out for n in networks])
        return self.run_matrices(w_in, w_out, trials, stages.pop())


def run_scenes(name: str) -> tuple[tuple[Scene, ...], int]:
    """The scenes of a run and how many of them are for training: ``"paper"`` (the 12
    placements, all of them for training and testing, as the paper) or a generated benchmark
    (:func:`oscar_kit.scene_gen.load_benchmark`: its training scenes, then its held-out test
    scenes)."""
    if name == "paper":
        scenes = tuple(paper_scenes())
        return scenes, len(scenes)
    from oscar_kit.scene_gen import load_benchmark

    bench = load_benchmark(name)
    return (*bench.train, *bench.test), len(bench.train)


def sample_trials(
    robot: Oscar6,
    targets: FloatArray,
    rngs: Sequence[np.random.Generator],
    runner: TrialRunner,
    blocked: Sequence[bool] = (),
) -> TrialSet:
    """One trial per generator: a random placement and target valid together, a random start.

    Where ``blocked[i]`` is true, trial ``i`` is drawn again until its box is in the way: the
    straight line from the start hand position to the target passes within the hand radius of
    the box (:func:`box_in_the_way`).
    """
    placements, tasks, chosen = [], [], []
    hard = list(blocked) + [False] * (len(rngs) - len(blocked))
    fixed: dict[int, FloatArray] = {}
    for i, rng in enumerate(rngs):
        while True:
            k = runner.train_scenes[int(rng.integers(len(runner.train_scenes)))]
            target = targets[int(rng.integers(len(targets)))]
            task = runner.task(k, PRIMARY_STEP_DEG)
            if not runner.valid_target(k, target):
                continue
            if not hard[i]:
                break
            start = task.sample_start(rng)
            if box_in_the_way(robot, task, start, target):
                fixed[i] = start
                break
        placements.append(k)
        tasks.append(task)
        chosen.append(target)
    rest = [i for i in range(len(rngs)) if i not in fixed]
    starts = np.zeros((len(rngs), robot.nq))
    if rest:
        starts[rest] = sample_starts_by_task(
            [tasks[i] for i in rest], [rngs[i] for i in rest], runner.world
        )
    for i, start in fixed.items():
        starts[i] = start
    return TrialSet(np.array(placements, np.int64), starts, np.array(chosen).reshape(-1, 3))


def box_in_the_way(
    robot: Oscar6, task: ReachTask, start_q: FloatArray, target: FloatArray, n: int = 32
) -> bool:
    """Whether the straight line from the start hand position to ``target`` [m] passes within
    the hand radius of one of the task's obstacles (so the direct path would hit it)."""
    hand = robot.hand_position(start_q)
    points = hand + np.linspace(0.0, 1.0, n)[:, None] * (np.asarray(target) - hand)
    radius = task.checker.hand_radius_m
    return any(bool(np.min(o.distance(points, radius)) < radius) for o in task.scene.obstacles)


def boxes_in_the_way(runner: TrialRunner, trials: TrialSet, n: int = 32) -> npt.NDArray[np.bool_]:
    """:func:`box_in_the_way` for every trial of ``trials`` at once (the same decisions: the
    batched forward kinematics and the same points, bit for bit), on the runner's tasks."""
    hand = runner.world.kinematics.hand_position(trials.start_q)
    t = np.linspace(0.0, 1.0, n)[None, :, None]
    points = hand[:, None, :] + t * (trials.target - hand)[:, None, :]
    way = np.zeros(len(hand), dtype=bool)
    for k in np.unique(trials.placement).tolist():
        rows = np.flatnonzero(trials.placement == k)
        task = runner.task(int(k), PRIMARY_STEP_DEG)
        radius = task.checker.hand_radius_m
        near = points[rows].reshape(-1, 3)
        for o in task.scene.obstacles:
            gap = o.distance(near, radius).reshape(len(rows), n).min(axis=1)
            way[rows] |= gap < radius
    return way


def moves_needed(
    ik: ElbowArmIK, trials: TrialSet, step_deg: float = PRIMARY_STEP_DEG
) -> npt.NDArray[np.int64]:
    """For each trial, the fewest moves of at most ``step_deg`` per joint from its start to the
    nearest IK solution of its target (:meth:`~oscar_kit.ik.ElbowArmIK.full_pace_moves`): the
    part of the move budget the trial needs at least, obstacles aside."""
    idx = list(ik.robot.controlled)
    step = math.radians(step_deg)
    return np.array(
        [
            ik.full_pace_moves(t, q[idx], step)
            for q, t in zip(trials.start_q, trials.target, strict=True)
        ],
        dtype=np.int64,
    ).reshape(len(trials))


def draw_with_share(
    draw: Callable[[int, int], TrialSet],
    n: int,
    share: float,
    keep: Callable[[TrialSet], npt.NDArray[np.bool_]],
    what: str,
    draws_per_trial: int = 10,
) -> TrialSet:
    """``n`` trials, a ``share`` of them of a kind: candidates ``0 .. n_free - 1`` of
    ``draw(lo, hi)`` (candidates ``lo .. hi - 1``) are the natural trials, then come the first
    candidates from ``n_free`` on that ``keep`` accepts, ``round(share * n)`` of them. Each
    candidate has its own generator, so the trials do not depend on how many candidates are
    drawn at a time: ``draws_per_trial`` per trial still wanted (about the inverse of the
    kind's natural share) only saves work.

    Raises:
        InvalidArgument: Fewer than one candidate in :data:`MAX_DRAWS_PER_TRIAL` is of the kind
            (``what`` names it in the message).
    """
    n_kind = round(share * n)
    n_free = n - n_kind
    parts = [draw(0, n_free)]
    found, lo = 0, n_free
    while found < n_kind:
        if lo > n_free + MAX_DRAWS_PER_TRIAL * n_kind:
            raise InvalidArgument(
                f"no {n_kind} trials {what} among {lo - n_free} draws; lower its share"
            )
        hi = lo + max(64, draws_per_trial * (n_kind - found))
        pool = draw(lo, hi)
        rows = np.flatnonzero(keep(pool))[: n_kind - found]
        parts.append(TrialSet(pool.placement[rows], pool.start_q[rows], pool.target[rows]))
        found, lo = found + len(rows), hi
    return TrialSet(
        np.concatenate([p.placement for p in parts]),
        np.concatenate([p.start_q for p in parts]),
        np.concatenate([p.target for p in parts]),
    )


def training_trials(
    robot: Oscar6,
    config: EvolutionConfig,
    generation: int,
    runner: TrialRunner,
    networks: tuple[int, int] | None = None,
) -> TrialSet:
    """The generation's training trials, ``trials_per_network`` per blueprint.

    Network ``i``'s trial ``j`` is row ``i * trials_per_network + j``. Each trial is drawn from
    its own stream: ``(seed, generation, 2, i)`` for ``j = 0`` (the paper's single trial) and
    ``(seed, generation, 2, i, j)`` after it; with ``common_trials`` every network gets the
    same trials, ``(seed, generation, 4, j)``. ``networks = (start, stop)`` draws only the
    trials of networks ``start .. stop - 1`` (the same trials, rows from 0): a worker draws its
    share of a generation itself.
    """
    k = config.trials_per_network
    start, stop = (0, config.params.n_blueprints) if networks is None else networks
    if config.common_trials:
        shared = [
            np.random.default_rng([config.seed, generation, _STREAM_COMMON, j]) for j in range(k)
        ]
        blocked = [j < config.blocked_trials for j in range(k)]
        one = sample_trials(robot, paper_targets().train, shared, runner, blocked)
        rows = np.tile(np.arange(k), stop - start)
        return TrialSet(one.placement[rows], one.start_q[rows], one.target[rows])
    rngs = [
        np.random.default_rng([config.seed, generation, _STREAM_TRAIN, i] + ([j] if j else []))
        for i in range(start, stop)
        for j in range(k)
    ]
    return sample_trials(robot, paper_targets().train, rngs, runner)


def trial_rules(config: EvolutionConfig, primary: ControllerNetwork | None) -> ReachRules:
    """The rules of a run's trials, at the primary's step limit and the run's evolution budget
    (:attr:`~oscar_kit.evolution.config.EvolutionConfig.moves_evolved`): the run's own, except
    that a secondary stage behind a primary whose layout
    :meth:`~oscar_kit.world.layout.SensorLayout.extends` the stage's sensors runs under the
    primary's layout (a two-stage controller reads one layout), with the run's noise
    settings; its networks read the first of those sensors, their own
    (:func:`~oscar_kit.network.widen_labels`).

    Raises:
        InvalidArgument: The primary reads another layout, not one that extends the run's.
    """
    rules = config.rules.replace(step_limit_deg=PRIMARY_STEP_DEG, max_moves=config.moves_evolved)
    if config.stage != "secondary" or primary is None:
        return rules
    theirs, mine = primary.layout, config.layout
    if same_sensors(theirs, mine) or mine.shortens(theirs):
        return rules
    if mine.range_m < theirs.range_m:
        # A secondary that reads its primary's sensors nearer (a 10 cm secondary behind a
        # 20 cm primary): the primary's layout at the secondary's range.
        theirs = theirs.at_range(mine.range_m)
    if not (same_sensors(theirs, mine) or theirs.extends(mine)):
        raise InvalidArgument(
            f"the primary {config.primary_path!r} reads sensor layout {theirs.name!r}; the "
            f"secondary stage runs it under its own sensors {mine.name!r}, or under the "
            f"primary's if that layout reads the stage's sensors first (at the stage's range "
            f"or a longer one): evolve the secondary with sensors={primary.layout.name!r}, or "
            f"with a layout whose sites are the first of it"
        )
    noise = {k: getattr(mine, k) for k in ("noise_cm", "dropout", "seed", "noise_when_clear")}
    return rules.replace(sensors=theirs.without_noise().replace(**noise))


#: A worker's trial runner for the run it last served: (key, runner).
_WORKER_RUNNER: list[tuple[str, TrialRunner]] = []


def draw_and_run(
    backend: BatchedBackend,
    config: EvolutionConfig,
    primary: ControllerNetwork | None,
    generation: int,
    networks: tuple[int, int],
    w_in: FloatArray,
    w_out: FloatArray,
) -> Outcomes:
    """A worker's share of a generation: draw the training trials of ``networks`` (start,
    stop) and run their networks (``w_in``/``w_out``, one row per trial) on them, with the
    worker's back-end (:meth:`oscar_kit.rollout.parallel.SplitBackend.call`)."""
    runner = _worker_runner(backend, config, primary)
    trials = training_trials(backend.robot, config, generation, runner, networks)
    return runner.run_matrices(w_in, w_out, trials, config.stage)


def run_on_worker(
    backend: BatchedBackend,
    config: EvolutionConfig,
    primary: ControllerNetwork | None,
    w_in: FloatArray,
    w_out: FloatArray,
    trials: TrialSet,
    stage: str,
) -> Outcomes:
    """A network on given trials, on a worker (a generation's test, run while the next
    generation trains)."""
    return _worker_runner(backend, config, primary).run_matrices(w_in, w_out, trials, stage)


def _worker_runner(
    backend: BatchedBackend, config: EvolutionConfig, primary: ControllerNetwork | None
) -> TrialRunner:
    """The worker's trial runner for a run (kept while the worker serves that run)."""
    import json

    key = json.dumps(config.to_dict(), sort_keys=True)
    if primary is not None:
        key += primary.labels.tobytes().hex() + primary.weights.tobytes().hex()
    if not _WORKER_RUNNER or _WORKER_RUNNER[0][0] != key:
        rules = trial_rules(config, primary)
        _WORKER_RUNNER[:] = [
            (key, TrialRunner(backend.robot, rules, primary, backend, config.scenes))
        ]
    return _WORKER_RUNNER[0][1]


def concat_outcomes(parts: Sequence[Outcomes]) -> Outcomes:
    """Outcomes of consecutive sets of trials as one."""

    def cat(name: str) -> npt.NDArray[Any]:
        return np.concatenate([getattr(p, name) for p in parts])

    return Outcomes(
        cat("score"),
        cat("final_distance_cm"),
        cat("outcome"),
        cat("moves"),
        cat("final_q"),
        cat("start_distance_cm"),
    )


def validation_trials(robot: Oscar6, seed: int, runner: TrialRunner, n: int = 50) -> TrialSet:
    """The run's ``n`` validation trials: training targets, placements and starts drawn once
    per run from ``(seed, 5, i)`` (``select_on="validation"`` chooses the best network on
    them, so that the test set only reports)."""
    rngs = [np.random.default_rng([seed, _STREAM_VALIDATION, i]) for i in range(n)]
    return sample_trials(robot, paper_targets().train, rngs, runner)


def test_trials(robot: Oscar6, seed: int, runner: TrialRunner) -> TrialSet:
    """The run's 50 test trials (one per test target, placement and start fixed per run)."""
    test = paper_targets().test
    placements, tasks, rngs = [], [], []
    for i, target in enumerate(test):
        rng = np.random.default_rng([seed, _STREAM_TEST, i])
        while True:
            k = runner.test_scenes[int(rng.integers(len(runner.test_scenes)))]
            task = runner.task(k, PRIMARY_STEP_DEG)
            if task.valid_target(target):
                break
        placements.append(k)
        tasks.append(task)
        rngs.append(rng)
    starts = sample_starts_by_task(tasks, rngs, runner.world)
    return TrialSet(np.array(placements, np.int64), starts, test.copy())
