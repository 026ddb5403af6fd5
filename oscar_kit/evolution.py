"""Evolution runs: the paper's primary and secondary stages with histories and checkpoints.

A run evolves one stage with :class:`~oscar_kit.sane.HierarchicalSANE` (design §6):

* every generation each blueprint's network is evaluated once, on a training target, a paper
  placement and a start drawn from ``default_rng([seed, generation, 2, index])`` (the paper's
  noisy single-trial fitness = the score);
* the generation's best network is tested on the 50 test targets, each with a placement and a
  start drawn once per run from ``default_rng([seed, 3, i])``; the overall best by that test
  (lowest mean final distance) is kept;
* at the end the overall best is evaluated on the full design §5 protocol.

Secondary stage: each trial first runs the fixed primary network (5° steps) until it stops, then
the secondary (1° steps) from there; the secondary's fitness is its score measured from where
it started, and its test distances are those of the combined controller.

Every random draw derives from ``(seed, generation, stream, index)``, so a run killed and
resumed from a checkpoint (``resume=True``) produces exactly the history of an uninterrupted
run; checkpoints are written atomically (a temporary file renamed over the old one). The
history's ``wall_time_s`` column is the only one that differs between two runs of one seed.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import Mode, check_mode
from oscar_kit.controller import PRIMARY_STEP_DEG, SECONDARY_STEP_DEG
from oscar_kit.errors import (
    FileFormatError,
    InvalidArgument,
    OscarError,
    RunExists,
    WorkerLost,
    check_choice,
    check_seed,
)
from oscar_kit.evaluation import Report
from oscar_kit.files import (
    FolderLock,
    atomic_write_text,
    check_output_dir,
    read_npz,
    read_npz_meta,
    temporary_path,
)
from oscar_kit.network import ControllerNetwork, check_scale
from oscar_kit.reach.rules import ReachRules
from oscar_kit.robot import Oscar6
from oscar_kit.rollout import BatchedBackend, RolloutBackend, TrialBatch, run_secondary
from oscar_kit.rollout.parallel import ProcessBackend, RayBackend
from oscar_kit.sane import HierarchicalSANE, NetworkBatch, SANEParams, SANEState
from oscar_kit.sane.operators import ranking
from oscar_kit.scene import N_PAPER_PLACEMENTS, paper_scenes
from oscar_kit.targets import paper_targets
from oscar_kit.task import (
    DEFAULT_JOINT_LIMITS,
    MAX_MOVES,
    OUTCOMES,
    JointLimitRule,
    ReachTask,
    check_joint_limits,
    sample_starts_by_task,
)
from oscar_kit.world.model import World

FloatArray = npt.NDArray[np.float64]
STAGES = ("primary", "secondary")
CHECKPOINT = "checkpoint.npz"
HISTORY_COLUMNS = (
    "generation",
    "best_train_score",
    "mean_train_score",
    "test_mean_distance_cm",
    "test_pct_within_10cm",
    "test_pct_collision",
    "best_so_far_mean_distance_cm",
    "best_so_far_pct_within_10cm",
    "best_so_far_pct_collision",
    "evaluations",
    "moves",
    "wall_time_s",
)
_STREAM_TRAIN = 2
_STREAM_TEST = 3
_STREAM_COMMON = 4
_STREAM_VALIDATION = 5
SelectOn = Literal["test", "validation"]
FitnessRule = Literal["score", "log_distance"]
FITNESS_RULES: tuple[FitnessRule, ...] = ("score", "log_distance")
#: The distance added to both ends of the log-distance fitness [cm].
LOG_DISTANCE_EPS_CM = 1.0
SELECT_ON: tuple[SelectOn, ...] = ("test", "validation")
_LEGACY_DEFAULTS: dict[str, Any] = {
    "joint_limits": "end",
    "input_scale": 1.0,
    "output_scale": 1.0,
    "trials_per_network": 1,
    "common_trials": False,
    "fitness": "score",
    "collision_penalty": 0.0,
    "blocked_trials": 0,
    "select_on": "test",
}
_FORMAT_VERSION = 1


@dataclass(frozen=True)
class EvolutionConfig:
    """Settings of one evolution run.

    Attributes:
        stage: ``"primary"`` (5° steps) or ``"secondary"`` (1° steps, after a fixed primary).
        generations: Number of generations.
        seed: Seed of everything random in the run.
        mode: Collision mode, ``"hand"`` (paper) or ``"full_arm"``.
        params: SANE parameters (design §6 defaults).
        checkpoint_every: Write a checkpoint every this many generations (and at the end).
        max_moves: Moves per stage per trial.
        primary_path: The fixed primary network (secondary stage only).
        final_protocol: Evaluate the overall best on the full design §5 protocol at the end.
        workers: Worker processes for the rollouts (1 = batched rollouts in this process).
        ray_address: Run the rollouts on Ray: ``"local"`` starts a local instance (127.0.0.1,
            ``workers`` CPUs), ``"auto"`` or ``"HOST:PORT"`` attach to a running cluster.
            Every back-end gives the same history bit for bit.
        joint_limits: The task's joint-limit rule: ``"saturate"`` (default: joints stop at
            their limits) or ``"end"`` (a move past a limit ends the trial;
            :mod:`oscar_kit.task`).
        input_scale: The networks' input scale (:class:`~oscar_kit.network.ControllerNetwork`;
            *within the paper*: it fixes the inputs, not the weight scale). 1.0 = raw cm.
        output_scale: The networks' output scale, the gain of the magnitude sigmoids
            (:class:`~oscar_kit.network.ControllerNetwork`; *within the paper*).
        trials_per_network: Training trials per network per generation; the fitness is the
            mean score (*beyond the paper*, which evaluates each network on one trial).
        common_trials: Evaluate every network of a generation on the same
            ``trials_per_network`` trials (common random numbers, *beyond the paper*, whose
            networks each draw their own) instead of each on its own.
        fitness: A training trial's fitness: ``"score"`` (the paper: the fraction of the start
            distance covered) or ``"log_distance"`` (*beyond the paper*:
            ``log((d_start + 1 cm) / (d_final + 1 cm))``, which rewards every halving of the
            distance alike, so the last 10 cm weigh as much as the approach does).
        collision_penalty: Subtracted from a training trial's fitness when it ends in a
            collision (*beyond the paper*, whose fitness is the score alone; 0 = the paper).
        blocked_trials: With ``common_trials``, how many of the ``trials_per_network`` common
            trials are drawn with the box in the way of the direct path (*beyond the paper*,
            whose trials follow the natural distribution, where about one in ten is).
        select_on: How the overall best network is chosen from the generations' champions:
            ``"test"`` (the paper: by the mean distance on the run's 50 test trials) or
            ``"validation"`` (by 50 trials on training targets drawn once per run, so the
            test set only reports; the test trials are still run and recorded).
    """

    stage: str = "primary"
    generations: int = 200
    seed: int = 0
    mode: Mode = "hand"
    params: SANEParams = field(default_factory=SANEParams)
    checkpoint_every: int = 10
    max_moves: int = MAX_MOVES
    primary_path: str | None = None
    final_protocol: bool = True
    workers: int = 1
    ray_address: str | None = None
    joint_limits: JointLimitRule = DEFAULT_JOINT_LIMITS
    input_scale: float = 1.0
    output_scale: float = 1.0
    trials_per_network: int = 1
    common_trials: bool = False
    fitness: FitnessRule = "score"
    collision_penalty: float = 0.0
    blocked_trials: int = 0
    select_on: SelectOn = "test"

    def __post_init__(self) -> None:
        if self.stage not in STAGES:
            raise InvalidArgument(f"stage must be one of {STAGES}, got {self.stage!r}")
        check_mode(self.mode)
        check_joint_limits(self.joint_limits)
        check_seed(self.seed)
        if self.stage == "secondary" and self.primary_path is None:
            raise InvalidArgument("the secondary stage needs primary_path (a primary network .npz)")
        for name in ("generations", "checkpoint_every", "max_moves", "workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InvalidArgument(f"{name} must be a positive integer, got {value!r}")
        value = self.trials_per_network
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InvalidArgument(f"trials_per_network must be a positive integer, got {value!r}")
        object.__setattr__(self, "input_scale", check_scale("input_scale", self.input_scale))
        object.__setattr__(self, "output_scale", check_scale("output_scale", self.output_scale))
        if not isinstance(self.common_trials, bool):
            raise InvalidArgument(
                f"common_trials must be True or False, got {self.common_trials!r}"
            )
        check_choice("select_on rule", self.select_on, SELECT_ON)
        check_choice("fitness rule", self.fitness, FITNESS_RULES)
        penalty = self.collision_penalty
        if isinstance(penalty, bool) or not isinstance(penalty, int | float):
            raise InvalidArgument(f"collision_penalty must be a number >= 0, got {penalty!r}")
        if not (math.isfinite(penalty) and penalty >= 0.0):
            raise InvalidArgument(f"collision_penalty must be a number >= 0, got {penalty!r}")
        object.__setattr__(self, "collision_penalty", float(penalty))
        blocked = self.blocked_trials
        if isinstance(blocked, bool) or not isinstance(blocked, int) or blocked < 0:
            raise InvalidArgument(f"blocked_trials must be an integer >= 0, got {blocked!r}")
        if blocked and (not self.common_trials or blocked > self.trials_per_network):
            raise InvalidArgument(
                "blocked_trials needs common_trials and at most trials_per_network "
                f"({self.trials_per_network}) trials, got {blocked}"
            )

    @property
    def step_limit_deg(self) -> float:
        """The evolving stage's step limit [deg]."""
        return PRIMARY_STEP_DEG if self.stage == "primary" else SECONDARY_STEP_DEG

    @property
    def rules(self) -> ReachRules:
        """The evolving stage's trial rules (recorded in every network it saves)."""
        return ReachRules(self.mode, self.step_limit_deg, self.max_moves, self.joint_limits)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable settings."""
        out = asdict(self)
        out["params"] = self.params.to_dict()
        return out

    def same_run(self, other: dict[str, Any]) -> bool:
        """Whether a saved config describes the same run (``generations`` may differ)."""
        mine = self.to_dict()
        # Settings saved before a knob existed ran with its then-only value.
        theirs = {**_LEGACY_DEFAULTS, **other}
        if isinstance(theirs.get("params"), dict):
            theirs["params"] = {"neuron_mutation": "below_top", **theirs["params"]}
        for key in ("generations", "checkpoint_every", "final_protocol", "workers", "ray_address"):
            mine.pop(key, None)
            theirs.pop(key, None)
        return mine == theirs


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


@dataclass(frozen=True)
class RunResult:
    """What a finished run produced."""

    out_dir: Path
    history: list[dict[str, float]]
    best: ControllerNetwork
    best_generation: int
    final_report: Report | None
    state: SANEState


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
    ) -> None:
        self.robot = robot
        primary_rules = rules if isinstance(rules, ReachRules) else ReachRules.primary(rules)
        self.rules = primary_rules.replace(step_limit_deg=PRIMARY_STEP_DEG)
        self.mode = self.rules.mode
        self.primary = primary
        self.backend = BatchedBackend(robot) if backend is None else backend
        self._tasks: dict[tuple[int, float], ReachTask] = {}
        self.scenes = paper_scenes()
        self._world: World | None = None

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
                self.rules.replace(step_limit_deg=SECONDARY_STEP_DEG),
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
            k = int(rng.integers(N_PAPER_PLACEMENTS))
            target = targets[int(rng.integers(len(targets)))]
            task = runner.task(k, PRIMARY_STEP_DEG)
            if not task.valid_target(target):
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
    return any(bool(np.min(o.distance(points)) < radius) for o in task.scene.obstacles)


def training_trials(
    robot: Oscar6, config: EvolutionConfig, generation: int, runner: TrialRunner
) -> TrialSet:
    """The generation's training trials, ``trials_per_network`` per blueprint.

    Network ``i``'s trial ``j`` is row ``i * trials_per_network + j``. Each trial is drawn from
    its own stream: ``(seed, generation, 2, i)`` for ``j = 0`` (the paper's single trial) and
    ``(seed, generation, 2, i, j)`` after it; with ``common_trials`` every network gets the
    same trials, ``(seed, generation, 4, j)``.
    """
    k = config.trials_per_network
    if config.common_trials:
        shared = [
            np.random.default_rng([config.seed, generation, _STREAM_COMMON, j]) for j in range(k)
        ]
        blocked = [j < config.blocked_trials for j in range(k)]
        one = sample_trials(robot, paper_targets().train, shared, runner, blocked)
        rows = np.tile(np.arange(k), config.params.n_blueprints)
        return TrialSet(one.placement[rows], one.start_q[rows], one.target[rows])
    rngs = [
        np.random.default_rng([config.seed, generation, _STREAM_TRAIN, i] + ([j] if j else []))
        for i in range(config.params.n_blueprints)
        for j in range(k)
    ]
    return sample_trials(robot, paper_targets().train, rngs, runner)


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
            k = int(rng.integers(N_PAPER_PLACEMENTS))
            task = runner.task(k, PRIMARY_STEP_DEG)
            if task.valid_target(target):
                break
        placements.append(k)
        tasks.append(task)
        rngs.append(rng)
    starts = sample_starts_by_task(tasks, rngs, runner.world)
    return TrialSet(np.array(placements, np.int64), starts, test.copy())


def git_revision() -> str:
    """The source tree's git commit, or ``"unknown"``."""
    try:
        root = Path(__file__).resolve().parent.parent
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


class _Progress(NamedTuple):
    """A run's state after its last finished generation: what a checkpoint holds."""

    state: SANEState
    history: list[dict[str, float]]
    best: ControllerNetwork | None
    best_generation: int
    best_metrics: dict[str, float]


def _atomic_write_text(path: Path, text: str) -> None:
    atomic_write_text(path, text)


#: The files of a run in its folder (``overwrite`` removes exactly these).
RUN_FILES = (
    CHECKPOINT,
    "config.json",
    "history.csv",
    "history.json",
    "best.npz",
    "final_report.json",
    "validation.json",
)


class EvolutionRun:
    """One evolution run writing into ``out_dir``.

    Args:
        config: The run's settings.
        out_dir: Output folder (created); holds ``checkpoint.npz``, ``history.csv``,
            ``history.json``, ``best.npz``, ``config.json`` and ``final_report.json``.
        robot: The arm (the default OSCAR-6 if omitted).
        progress: Show a progress bar on stderr.
        command: The command line recorded as provenance in the saved network.
    """

    def __init__(
        self,
        config: EvolutionConfig,
        out_dir: str | Path,
        *,
        robot: Oscar6 | None = None,
        progress: bool = True,
        command: str | None = None,
    ) -> None:
        self.config = config
        self.out_dir = Path(out_dir)
        self.robot = Oscar6() if robot is None else robot
        self.progress = progress
        self.command = " ".join(sys.argv) if command is None else command
        self.sane = HierarchicalSANE(config.params)
        self.primary: ControllerNetwork | None = None
        if config.stage == "secondary" and config.primary_path is not None:
            self.primary = ControllerNetwork.load(config.primary_path)
            if self.primary.stage != "primary":
                raise InvalidArgument(f"{config.primary_path!r} is a {self.primary.stage} network")
        self.backend = make_run_backend(config, self.robot)
        #: The run after its last finished generation (what Ctrl-C checkpoints).
        self._progress: _Progress | None = None
        self.runner = TrialRunner(
            self.robot,
            config.rules.replace(step_limit_deg=PRIMARY_STEP_DEG),
            self.primary,
            self.backend,
        )
        self._test = test_trials(self.robot, config.seed, self.runner)
        self._validation = (
            validation_trials(self.robot, config.seed, self.runner)
            if config.select_on == "validation"
            else None
        )

    # ------------------------------------------------------------------ pieces
    def _network(self, batch: NetworkBatch, index: int) -> ControllerNetwork:
        cfg = self.config
        return ControllerNetwork(
            batch.labels[index],
            batch.weights[index],
            cfg.stage,
            {},
            cfg.input_scale,
            cfg.output_scale,
        )

    def evaluate_generation(self, batch: NetworkBatch, generation: int) -> Outcomes:
        """Each network of the generation on its training trials (``trials_per_network``
        each; network ``i``'s trials are rows ``i * k .. i * k + k - 1``)."""
        cfg = self.config
        trials = training_trials(self.robot, cfg, generation, self.runner)
        k = cfg.trials_per_network
        w_in = batch.w_in * cfg.input_scale if cfg.input_scale != 1.0 else batch.w_in
        w_out = batch.w_out * cfg.output_scale if cfg.output_scale != 1.0 else batch.w_out
        w_in, w_out = (np.repeat(w_in, k, axis=0), np.repeat(w_out, k, axis=0))
        return self.runner.run_matrices(w_in, w_out, trials, cfg.stage)

    def fitness(self, train: Outcomes) -> FloatArray:
        """Each network's fitness: the mean over its training trials of the ``fitness`` rule's
        value (the paper's score by default), less ``collision_penalty`` per collision."""
        cfg = self.config
        score = train.score
        if cfg.fitness == "log_distance":
            eps = LOG_DISTANCE_EPS_CM
            score = np.log((train.start_distance_cm + eps) / (train.final_distance_cm + eps))
        if cfg.collision_penalty:
            collided = train.outcome == OUTCOMES.index("collision")
            score = score - cfg.collision_penalty * collided
        return score.reshape(-1, cfg.trials_per_network).mean(axis=1)

    def test(self, net: ControllerNetwork) -> Outcomes:
        """A network on the run's 50 test trials (for a secondary: after the primary)."""
        return self.runner.run_matrices(net.w_in, net.w_out, self._test, net.stage)

    def validate(self, net: ControllerNetwork) -> Outcomes | None:
        """A network on the run's validation trials (``None`` unless ``select_on`` is
        ``"validation"``)."""
        if self._validation is None:
            return None
        return self.runner.run_matrices(net.w_in, net.w_out, self._validation, net.stage)

    def close(self) -> None:
        """Stop the rollout workers (if any)."""
        self.backend.close()

    def final_evaluation(self, net: ControllerNetwork) -> Report:
        """The design §5 protocol for a network (a secondary runs after the fixed primary), on
        the run's rollout back-end (the same report as :func:`oscar_kit.evaluate`)."""
        from oscar_kit.rollout.evaluate import evaluate_networks

        rules = self.runner.rules  # the primary's: the secondary runs at its own step limit
        if net.stage == "secondary" and self.primary is not None:
            return evaluate_networks(
                self.primary, net, robot=self.robot, backend=self.backend, rules=rules
            )
        return evaluate_networks(net, robot=self.robot, backend=self.backend, rules=rules)

    def _metadata(self, generation: int, test: dict[str, float]) -> dict[str, Any]:
        from oscar_kit import __version__

        return {
            "name": f"sane-{self.config.stage}-{self.config.mode}-seed{self.config.seed}",
            "stage": self.config.stage,
            "step_limit_deg": self.config.step_limit_deg,
            "mode": self.config.mode,
            "max_moves": self.config.max_moves,
            "joint_limits": self.config.joint_limits,
            "input_scale": self.config.input_scale,
            "output_scale": self.config.output_scale,
            "seed": self.config.seed,
            "generation": generation,
            "test": test,
            "primary": self.config.primary_path,
            "provenance": {
                "command": self.command,
                "oscar_kit_version": __version__,
                "git": git_revision(),
            },
        }

    # ------------------------------------------------------------------ files
    def _save_checkpoint(self, progress: _Progress, elapsed: float) -> None:
        arrays = {f"sane_{k}": v for k, v in progress.state.to_arrays().items()}
        if progress.best is not None:
            arrays["best_labels"] = progress.best.labels
            arrays["best_weights"] = progress.best.weights
        meta = {
            "format": "oscar_kit.EvolutionCheckpoint",
            "version": _FORMAT_VERSION,
            "config": self.config.to_dict(),
            "history": progress.history,
            "best_generation": progress.best_generation,
            "best_metrics": progress.best_metrics,
            "elapsed_s": elapsed,
        }
        tmp = temporary_path(self.out_dir / CHECKPOINT, ".npz")
        arrays["meta"] = np.array(json.dumps(meta))
        try:
            np.savez(tmp, **arrays)  # type: ignore[arg-type]
            os.replace(tmp, self.out_dir / CHECKPOINT)
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()

    def _load_checkpoint(self) -> tuple[_Progress, float]:
        path = self.out_dir / CHECKPOINT
        if not path.is_file():
            raise FileFormatError(f"no checkpoint to resume from: {str(path)!r}")
        data = read_npz(path, "checkpoint")
        meta = read_npz_meta(data, path, "checkpoint")
        if (
            meta.get("format") != "oscar_kit.EvolutionCheckpoint"
            or meta.get("version") != _FORMAT_VERSION
        ):
            raise FileFormatError(
                f"{str(path)!r} is not an oscar_kit evolution checkpoint (v{_FORMAT_VERSION})"
            )
        if not isinstance(meta.get("config"), dict) or not self.config.same_run(meta["config"]):
            raise InvalidArgument(
                f"the checkpoint in {str(self.out_dir)!r} belongs to another run "
                f"({meta.get('config')}); use another --out or the same settings"
            )
        try:
            state = SANEState.from_arrays(data, prefix="sane_").check(self.config.params)
            best = None
            if "best_labels" in data:
                best = ControllerNetwork(
                    np.array(data["best_labels"]),
                    np.array(data["best_weights"]),
                    self.config.stage,
                    self._metadata(meta["best_generation"], meta["best_metrics"]),
                    self.config.input_scale,
                    self.config.output_scale,
                )
            history = list(meta["history"])
            best_generation = int(meta["best_generation"])
            best_metrics = dict(meta["best_metrics"])
            elapsed = float(meta["elapsed_s"])
        except OscarError as exc:
            raise FileFormatError(f"checkpoint {str(path)!r} is damaged: {exc}") from exc
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise FileFormatError(f"checkpoint {str(path)!r} is damaged: {exc!r}") from exc
        if len(history) != state.generation:
            raise FileFormatError(
                f"checkpoint {str(path)!r} is damaged: {len(history)} generations of history "
                f"for a population at generation {state.generation}"
            )
        return _Progress(state, history, best, best_generation, best_metrics), elapsed

    def _write_history(self, history: list[dict[str, float]]) -> None:
        _atomic_write_text(self.out_dir / "history.json", json.dumps(history, indent=1))
        tmp = temporary_path(self.out_dir / "history.csv")
        with tmp.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(HISTORY_COLUMNS))
            writer.writeheader()
            writer.writerows(history)
        os.replace(tmp, self.out_dir / "history.csv")

    # ------------------------------------------------------------------ loop
    def run(
        self,
        resume: bool = False,
        callbacks: Sequence[Callable[[dict[str, float]], None]] = (),
        stop_after: int | None = None,
        *,
        overwrite: bool = False,
    ) -> RunResult:
        """Evolve to ``config.generations`` generations (continuing a checkpoint if ``resume``).

        The output folder is owned by this run while it runs (an exclusive lock: a second run
        into the same folder is refused with :class:`~oscar_kit.errors.FolderLocked`). A folder
        that already holds a run is refused (:class:`~oscar_kit.errors.RunExists`) unless
        ``resume`` (continue it; refused, with nothing in the folder changed, if its checkpoint
        belongs to other settings) or ``overwrite`` (replace it). ``KeyboardInterrupt`` (Ctrl-C)
        writes a checkpoint of the generations done, then propagates.

        ``stop_after`` ends the loop after that many generations of this call (without the final
        evaluation): it stands for a killed run in tests. The rollout workers are stopped when
        the call returns or raises.
        """
        if resume and overwrite:
            raise InvalidArgument("resume and overwrite exclude each other")
        self.out_dir = check_output_dir(self.out_dir, "output folder")
        try:
            with FolderLock(self.out_dir, "evolution run"):
                held = [n for n in RUN_FILES if (self.out_dir / n).exists()]
                if held and not resume and not overwrite:
                    raise RunExists(
                        f"{str(self.out_dir)!r} already holds a run ({', '.join(held)}); "
                        "continue it with --resume (resume=True) or replace it with "
                        "--overwrite (overwrite=True)"
                    )
                if overwrite:
                    for name in held:
                        (self.out_dir / name).unlink()
                return self._run(resume, callbacks, stop_after)
        finally:
            self.close()

    def _run(
        self,
        resume: bool,
        callbacks: Sequence[Callable[[dict[str, float]], None]],
        stop_after: int | None,
    ) -> RunResult:
        cfg = self.config
        elapsed = 0.0
        if resume and (self.out_dir / CHECKPOINT).is_file():
            progress, elapsed = self._load_checkpoint()
        elif resume:
            raise FileFormatError(f"--resume: no checkpoint in {str(self.out_dir)!r}")
        else:
            state = self.sane.init(np.random.default_rng([cfg.seed, 0, 0]))
            progress = _Progress(state, [], None, -1, {})
        # Written only now that a checkpoint to resume (if any) has been accepted.
        _atomic_write_text(self.out_dir / "config.json", json.dumps(cfg.to_dict(), indent=1))
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(
                total=cfg.generations,
                initial=progress.state.generation,
                desc=f"evolve {cfg.stage}/{cfg.mode}",
                unit="gen",
                file=sys.stderr,
            )
        started = time.perf_counter() - elapsed
        try:
            return self._loop(progress, started, bar, callbacks, stop_after)
        except (KeyboardInterrupt, WorkerLost):
            # Ctrl-C (or SIGTERM, which the CLI turns into KeyboardInterrupt), or a rollout
            # worker lost for good: keep every generation done so far, then let it propagate.
            if bar is not None:
                bar.close()
            if self._progress is not None:
                self._save_checkpoint(self._progress, time.perf_counter() - started)
                self._write_history(self._progress.history)
            raise

    def _loop(
        self,
        progress: _Progress,
        started: float,
        bar: Any,
        callbacks: Sequence[Callable[[dict[str, float]], None]],
        stop_after: int | None,
    ) -> RunResult:
        cfg = self.config
        state, history, best, best_generation, best_metrics = progress
        history = list(history)
        evaluations = int(history[-1]["evaluations"]) if history else 0
        moves = int(history[-1]["moves"]) if history else 0
        done_here = 0
        self._progress = progress
        while state.generation < cfg.generations:
            g = state.generation
            batch = self.sane.ask(state)
            train = self.evaluate_generation(batch, g)
            fitness = self.fitness(train)
            champion = int(ranking(fitness)[0])
            net = self._network(batch, champion)
            tested = self.test(net)
            metrics = _trial_metrics(tested)
            validated = self.validate(net)
            if validated is not None:
                metrics.update({f"validation_{k}": v for k, v in _trial_metrics(validated).items()})
            key = "mean_distance_cm" if validated is None else "validation_mean_distance_cm"
            if best is None or metrics[key] < best_metrics[key]:
                best = replace_network(net, self._metadata(g, metrics))
                best_generation, best_metrics = g, metrics
            evaluations += len(train.score) + len(self._test)
            moves += int(train.moves.sum() + tested.moves.sum())
            if validated is not None:
                evaluations += len(validated.score)
                moves += int(validated.moves.sum())
            row = {
                "generation": g,
                "best_train_score": float(fitness[champion]),
                "mean_train_score": float(np.nanmean(fitness)),
                "test_mean_distance_cm": metrics["mean_distance_cm"],
                "test_pct_within_10cm": metrics["pct_within_10cm"],
                "test_pct_collision": metrics["pct_collision"],
                "best_so_far_mean_distance_cm": best_metrics["mean_distance_cm"],
                "best_so_far_pct_within_10cm": best_metrics["pct_within_10cm"],
                "best_so_far_pct_collision": best_metrics["pct_collision"],
                "evaluations": evaluations,
                "moves": moves,
                "wall_time_s": time.perf_counter() - started,
            }
            new_state = self.sane.tell(state, fitness, np.random.default_rng([cfg.seed, g, 1]))
            history.append(row)
            state = new_state
            self._progress = _Progress(state, list(history), best, best_generation, best_metrics)
            for callback in callbacks:
                callback(row)
            if bar is not None:
                bar.set_postfix(best_cm=f"{best_metrics['mean_distance_cm']:.1f}", refresh=False)
                bar.update(1)
            done_here += 1
            last = state.generation == cfg.generations
            if (
                last
                or state.generation % cfg.checkpoint_every == 0
                or (stop_after and done_here >= stop_after)
            ):
                self._save_checkpoint(self._progress, time.perf_counter() - started)
                self._write_history(history)
            if stop_after is not None and done_here >= stop_after and not last:
                if bar is not None:
                    bar.close()
                if best is None:
                    raise InvalidArgument("the run has no generations to report")
                return RunResult(self.out_dir, history, best, best_generation, None, state)
        if bar is not None:
            bar.close()
        if best is None:
            raise InvalidArgument("the run has no generations to report")
        best.save(self.out_dir / "best.npz")
        report = None
        if cfg.final_protocol:
            report = self.final_evaluation(best)
            _atomic_write_text(
                self.out_dir / "final_report.json", json.dumps(report.to_dict(), indent=1)
            )
        self._write_history(history)
        return RunResult(self.out_dir, history, best, best_generation, report, state)


def make_run_backend(config: EvolutionConfig, robot: Oscar6) -> RolloutBackend:
    """The rollout back-end of a run's settings (batched, processes or Ray)."""
    if config.ray_address is not None:
        address = None if config.ray_address == "local" else config.ray_address
        return RayBackend(robot, workers=config.workers, address=address)
    if config.workers > 1:
        return ProcessBackend(robot, workers=config.workers)
    return BatchedBackend(robot)


def replace_network(net: ControllerNetwork, metadata: dict[str, Any]) -> ControllerNetwork:
    """A copy of ``net`` with new metadata."""
    return ControllerNetwork(
        net.labels.copy(),
        net.weights.copy(),
        net.stage,
        metadata,
        net.input_scale,
        net.output_scale,
    )


def _trial_metrics(outcomes: Outcomes) -> dict[str, float]:
    """Mean final distance [cm], % within 10 cm and % collisions of a set of trials."""
    return {
        "mean_distance_cm": float(outcomes.final_distance_cm.mean()),
        "pct_within_10cm": float(100 * np.mean(outcomes.final_distance_cm < 10.0)),
        "pct_collision": float(100 * np.mean(outcomes.outcome == OUTCOMES.index("collision"))),
    }


def generations_to(history: Sequence[dict[str, float]], threshold_cm: float = 10.0) -> int | None:
    """First generation whose best-so-far mean test distance is below ``threshold_cm``."""
    for row in history:
        if row["best_so_far_mean_distance_cm"] < threshold_cm:
            return int(row["generation"])
    return None


__all__ = [
    "CHECKPOINT",
    "HISTORY_COLUMNS",
    "STAGES",
    "EvolutionConfig",
    "EvolutionRun",
    "Outcomes",
    "RunResult",
    "TrialRunner",
    "TrialSet",
    "box_in_the_way",
    "generations_to",
    "git_revision",
    "replace_network",
    "sample_trials",
    "test_trials",
    "training_trials",
    "validation_trials",
]
