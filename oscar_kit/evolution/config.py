"""The settings of one evolution run (:class:`EvolutionConfig`), every knob labelled."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import Mode, check_mode
from oscar_kit.controller import PRIMARY_STEP_DEG, SECONDARY_STEP_DEG
from oscar_kit.errors import (
    InvalidArgument,
    check_choice,
    check_seed,
)
from oscar_kit.network import check_scale
from oscar_kit.reach.rules import ReachRules, check_full_step_at
from oscar_kit.sane import SANEParams
from oscar_kit.task import (
    DEFAULT_JOINT_LIMITS,
    MAX_MOVES,
    JointLimitRule,
    check_joint_limits,
)
from oscar_kit.world.layout import SensorLayout, get_layout

FloatArray = npt.NDArray[np.float64]
STAGES = ("primary", "secondary")
SelectOn = Literal["test", "validation"]
BlockedRule = Literal["hand_path", "start_collides"]
#: How the reflex picks its blocked trials (:attr:`EvolutionConfig.reflex_blocked_rule`).
BLOCKED_RULES: tuple[BlockedRule, ...] = ("hand_path", "start_collides")
KeepRule = Literal["best", "last"]
#: Which of the reflex's search means it keeps (:attr:`EvolutionConfig.reflex_keep`).
KEEP_RULES: tuple[KeepRule, ...] = ("best", "last")
FitnessRule = Literal["score", "log_distance"]
FITNESS_RULES: tuple[FitnessRule, ...] = ("score", "log_distance")
#: The distance added to both ends of the log-distance fitness [cm].
LOG_DISTANCE_EPS_CM = 1.0
SELECT_ON: tuple[SelectOn, ...] = ("test", "validation")
#: The polish stage's settings (:mod:`oscar_kit.evolution.polish`).
POLISH_KNOBS = (
    "polish_generations",
    "polish_trials",
    "polish_popsize",
    "polish_sigma",
    "polish_select_trials",
    "polish_select_every",
    "polish_far",
    "polish_far_moves",
    "polish_penalty",
    "polish_dense",
)
#: The reflex stage's own settings (:mod:`oscar_kit.evolution.reflex`; it is sized by the
#: polish's trial, population and selection settings).
REFLEX_KNOBS = (
    "reflex_generations",
    "reflex_sensors",
    "reflex_blocked",
    "reflex_blocked_rule",
    "reflex_penalty",
    "reflex_sigma",
    "reflex_noise_cm",
    "reflex_dropout",
    "reflex_popsize",
    "reflex_trials",
    "reflex_keep",
)
#: Reflex knobs that choose among the search's means without changing the search: a finished
#: reflex's checkpoint serves every value of them.
REFLEX_CHOICE_KNOBS = ("reflex_keep",)
_LEGACY_DEFAULTS: dict[str, Any] = {
    "joint_limits": "end",
    "input_scale": 1.0,
    "output_scale": 1.0,
    "full_step_at": 1.0,
    "trials_per_network": 1,
    "common_trials": False,
    "fitness": "score",
    "collision_penalty": 0.0,
    "fitness_eps_cm": 1.0,
    "blocked_trials": 0,
    "select_on": "test",
    "sensors": "paper",
    "sensor_noise_cm": 0.0,
    "sensor_dropout": 0.0,
    "scenes": "paper",
    "collision_voids": False,
    "polish_generations": 0,
    "polish_trials": 200,
    "polish_popsize": 32,
    "polish_sigma": 0.3,
    "polish_select_trials": 500,
    "polish_select_every": 10,
    "polish_far": 0.0,
    "polish_far_moves": 25,
    "polish_penalty": 0.0,
    "polish_dense": False,
    "reflex_generations": 0,
    "reflex_sensors": None,
    "reflex_blocked": 0.5,
    "reflex_blocked_rule": "hand_path",
    "reflex_penalty": 1.0,
    "reflex_sigma": 0.5,
    "reflex_noise_cm": 0.0,
    "reflex_dropout": 0.0,
    "reflex_popsize": None,
    "reflex_trials": None,
    "reflex_keep": "best",
    "evolve_moves": None,
}


def with_legacy_defaults(saved: dict[str, Any], keys: Iterable[str]) -> dict[str, Any]:
    """``saved`` (settings written by an earlier version) with each knob of ``keys`` it lacks
    set to the one value that knob had before it existed (a checkpoint saved before a knob was
    added was made with that value)."""
    missing = {k: _LEGACY_DEFAULTS[k] for k in keys if k in _LEGACY_DEFAULTS and k not in saved}
    return {**missing, **saved}


def _check_integer(name: str, value: object, minimum: int) -> None:
    """Refuse a setting that is not an integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        what = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise InvalidArgument(f"{name} must be {what}, got {value!r}")


def check_reflex_layout(layout: SensorLayout, network: SensorLayout) -> SensorLayout:
    """``layout`` if a network reading ``network`` can be taught a reflex under it: the same
    reading and offset cap (and joint inputs, or none), at least the network's sensors, any
    range. The network's sensors are read as the first of the layout's (e.g. ``paper_camera``'s
    six hand sensors, the first six of ``arm_camera``), and the layout's further sensors start
    with weight 0, so a network can grow into a layout that sees more. A longer or shorter
    range keeps free space as it was: under ``"distance"`` the reflex first scales the
    network's sensor weights by the ratio of the ranges, so that clear sensors feed every
    hidden unit what they fed it before; under ``"proximity"`` a clear sensor reads 0 at any
    range.

    Raises:
        InvalidArgument: They differ in any of these, or the layout has fewer sensors (the
            message names both).
    """

    def shape(x: SensorLayout) -> str:
        joints = ", joint angles" if x.joint_inputs else ""
        bias = ", a bias input" if x.bias_input else ""
        cap = f"offset cap {x.offset_cap!r} at {x.offset_cap_cm:g} cm"
        return f"{x.n_sensors} sensors, {x.reading!r}{joints}{bias}, {cap}"

    def inputs(x: SensorLayout) -> tuple[object, ...]:
        return (x.reading, x.joint_inputs, x.offset_cap, x.offset_cap_cm, x.bias_input)

    if inputs(layout) != inputs(network) or layout.n_sensors < network.n_sensors:
        raise InvalidArgument(
            f"reflex_sensors {layout.name!r} ({shape(layout)}) must have the network's "
            f"reading, joint inputs, bias input and offset cap and at least its sensors "
            f"({network.name!r}: {shape(network)}); set reflex_sensors to such a layout, or "
            "reflex_generations=0"
        )
    return layout


def _check_number(name: str, value: object, bound: str) -> float:
    """``value`` as a float, refused unless a finite number ``> 0`` or ``>= 0`` (``bound``)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidArgument(f"{name} must be a number {bound}, got {value!r}")
    ok = value > 0.0 if bound == "> 0" else value >= 0.0
    if not (math.isfinite(value) and ok):
        raise InvalidArgument(f"{name} must be a finite number {bound}, got {value!r}")
    return float(value)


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
        max_moves: Moves per stage per trial: the task's budget, which the run's networks
            record and its final protocol uses.
        evolve_moves: The move budget the run evolves under instead (primary stage only):
            every trial of SANE, the polish and the reflex (training, selection and the
            per-generation test and validation trials) ends after this many moves, while the
            networks record ``max_moves`` and are reported under it (*beyond the paper*, whose
            networks evolve under the task's 40; ``None``: ``max_moves``). A budget below the
            task's asks for pace, which the long turns need.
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
        full_step_at: The magnitude activation that takes the full step: a joint moves by
            ``min(1, magnitude / full_step_at)`` of the step limit
            (:attr:`~oscar_kit.reach.rules.ReachRules.full_step_at`). 1.0 is the paper's
            normalisation, under which a sigmoid never takes the full 5°; below 1 is *beyond
            the paper*. The networks record it and replay under it.
        trials_per_network: Training trials per network per generation; the fitness is the
            mean score (*beyond the paper*, which evaluates each network on one trial).
        common_trials: Evaluate every network of a generation on the same
            ``trials_per_network`` trials (common random numbers, *beyond the paper*, whose
            networks each draw their own) instead of each on its own.
        fitness: A training trial's fitness: ``"score"`` (the paper: the fraction of the start
            distance covered) or ``"log_distance"`` (*beyond the paper*:
            ``log((d_start + 1 cm) / (d_final + 1 cm))``, which rewards every halving of the
            distance alike, so the last 10 cm weigh as much as the approach does).
        fitness_eps_cm: The distance added to both ends of the log-distance fitness [cm]
            (*beyond the paper*, as that fitness is). 1 cm (the default) rewards every halving
            alike down to about 1 cm; 10 cm rewards little inside about 10 cm, the primary's
            goal, so the far trials weigh more against precision near the target.
        collision_penalty: Subtracted from a training trial's fitness when it ends in a
            collision (*beyond the paper*, whose fitness is the score alone; 0 = the paper).
        blocked_trials: With ``common_trials``, how many of the ``trials_per_network`` common
            trials are drawn with the box in the way of the direct path (*beyond the paper*,
            whose trials follow the natural distribution, where about one in ten is).
        select_on: How the overall best network is chosen from the generations' champions:
            ``"test"`` (the paper: by the mean distance on the run's 50 test trials) or
            ``"validation"`` (by 50 trials on training targets drawn once per run, so the
            test set only reports; the test trials are still run and recorded).
        sensors: The networks' sensor layout, a name in :data:`~oscar_kit.world.layout.LAYOUTS`
            (``"paper"``: the paper's six hand sensors, 9 inputs; ``"arm"``: also two rings of
            four on the forearm, 17 inputs, *beyond the paper*, its §6 next step). SANE's units
            (``params.n_units``) follow it. A secondary stage runs under its primary's layout
            if that layout extends this one (e.g. ``"paper_camera"`` behind an
            ``"arm_camera"`` primary): its networks read these sensors of it, the others
            unconnected (:func:`~oscar_kit.evolution.trials.trial_rules`). Behind a primary
            of a longer range (e.g. ``"arm_camera_20cm"``) it reads the primary's layout at
            this layout's range, while the primary reads its own.
        sensor_noise_cm: Gaussian noise on every reading [cm] (*beyond the paper*; 0: none).
        sensor_dropout: Probability that a reading is missed and reads the range (*beyond the
            paper*; 0: none).
        collision_voids: A training trial that ends in a collision counts no progress: its
            fitness value is at most 0, as if the arm had not moved (*beyond the paper*, whose
            collided trial keeps the progress made before the hit; a penalty with no free
            constant).
        scenes: Where trials happen: ``"paper"`` (the 12 placements, one box each) or a
            generated benchmark (``"mixed-v1"``, :mod:`oscar_kit.scene_gen`: training and
            validation trials in its training scenes, the per-generation test and the final
            protocol in its held-out test scenes; *beyond the paper*, its §6 "less regular
            obstacles").
        polish_generations: After the last SANE generation, polish the overall best network's
            gene weights (connections fixed) for this many CMA-ES generations
            (:mod:`oscar_kit.evolution.polish`; *beyond the paper*; 0: no polish).
        polish_trials: Common training trials per CMA-ES generation (all candidates share
            them; drawn afresh each generation).
        polish_popsize: CMA-ES candidates per generation.
        polish_sigma: CMA-ES's initial step size, in gene-weight units (SANE's mutations add
            N(0, 1)).
        polish_select_trials: The fixed selection trials (training targets) the polish keeps
            its best network by.
        polish_select_every: Score the search's mean on the selection trials (and checkpoint)
            every this many generations (the reflex's too).
        polish_far: The share of the polish's training trials drawn from those that need at
            least ``polish_far_moves`` moves at the full step (the long turns; *beyond the
            paper*, whose trials follow the natural distribution, where about one in five
            needs 25 or more). The selection trials stay natural draws. Primary stage only.
        polish_far_moves: What "far" means for ``polish_far``: the fewest full-step moves from
            the start to the nearest IK solution of the target
            (:meth:`~oscar_kit.ik.ElbowArmIK.full_pace_moves`).
        polish_penalty: Subtracted from a polish candidate's fitness per collision (its share
            of collided trials times this), on top of the run's own fitness rule, which SANE
            shares (*beyond the paper*; 0: the run's fitness alone). The reflex keeps its own
            ``reflex_penalty``.
        polish_dense: Polish every one of the network's 16 x (inputs + 7) weights, not only
            the connections SANE chose: the start network is written with one gene per unit
            (absent connections at weight 0, repeated labels summed; the same network), so
            CMA-ES may also grow connections SANE left out (*beyond the paper*, whose networks
            keep SANE's connections; False: SANE's connections only).
        reflex_generations: After SANE (and the polish, if any), teach the primary to avoid
            for this many CMA-ES generations on its sensor-to-hidden weights alone, with its
            behaviour in free space held fixed (:mod:`oscar_kit.evolution.reflex`; *beyond the
            paper*; 0: no reflex). It takes ``reflex_trials`` trials and ``reflex_popsize``
            candidates per generation, and the polish's selection trials.
        reflex_sensors: The sensor layout the reflex reads, and the network after it (a name
            in :data:`~oscar_kit.world.layout.LAYOUTS` with the run's reading and at least its
            sensors, e.g. ``"paper_camera"``, the hand frame, ``"camera_20cm"``, which sees
            20 cm, or ``"arm_camera"``, which adds the forearm's rings at weight 0); ``None``:
            the run's own.
        reflex_blocked: The share of the reflex's trials drawn with the box in the way (see
            ``reflex_blocked_rule``).
        reflex_blocked_rule: What "in the way" means: ``"hand_path"`` (the box lies in the
            straight path of the hand) or ``"start_collides"`` (the start network collides on
            the trial, in the run's collision mode: in full-arm mode the links' collisions
            too, which the hand's path does not foresee). Both *beyond the paper*.
        reflex_penalty: Subtracted from a reflex trial's fitness when it ends in a collision.
        reflex_sigma: The reflex's initial CMA-ES step size, in weight units.
        reflex_noise_cm: Gaussian noise on every reading of the reflex's own trials (training
            and selection) [cm], seeded by the run's seed; the network still records the
            layout without it (*beyond the paper*: training under the noise a robot's sensors
            have, which the paper names as what simulation misses; 0: the run's own noise).
        reflex_dropout: Probability that a reading of the reflex's trials is missed and reads
            the range (as ``reflex_noise_cm``; 0: the run's own).
        reflex_popsize: The reflex's CMA-ES candidates per generation (*beyond the paper*;
            ``None``: ``polish_popsize``, as before this knob existed).
        reflex_trials: The reflex's common training trials per CMA-ES generation (*beyond the
            paper*; ``None``: ``polish_trials``, as before this knob existed).
        reflex_keep: Which search mean the reflex keeps: ``"best"`` (the one with the most
            selection trials within 10 cm without a collision, as the polish keeps) or
            ``"last"`` (the last generation's; *beyond the paper*, as the stage). The search
            is the same either way, so a finished reflex's checkpoint gives both.
    """

    stage: str = "primary"
    generations: int = 200
    seed: int = 0
    mode: Mode = "hand"
    params: SANEParams = field(default_factory=SANEParams)
    checkpoint_every: int = 10
    max_moves: int = MAX_MOVES
    evolve_moves: int | None = None
    primary_path: str | None = None
    final_protocol: bool = True
    workers: int = 1
    ray_address: str | None = None
    joint_limits: JointLimitRule = DEFAULT_JOINT_LIMITS
    input_scale: float = 1.0
    output_scale: float = 1.0
    full_step_at: float = 1.0
    trials_per_network: int = 1
    common_trials: bool = False
    fitness: FitnessRule = "score"
    collision_penalty: float = 0.0
    fitness_eps_cm: float = LOG_DISTANCE_EPS_CM
    blocked_trials: int = 0
    select_on: SelectOn = "test"
    sensors: str = "paper"
    sensor_noise_cm: float = 0.0
    sensor_dropout: float = 0.0
    scenes: str = "paper"
    collision_voids: bool = False
    polish_generations: int = 0
    polish_trials: int = 200
    polish_popsize: int = 32
    polish_sigma: float = 0.3
    polish_select_trials: int = 500
    polish_select_every: int = 10
    polish_far: float = 0.0
    polish_far_moves: int = 25
    polish_penalty: float = 0.0
    polish_dense: bool = False
    reflex_generations: int = 0
    reflex_sensors: str | None = None
    reflex_blocked: float = 0.5
    reflex_blocked_rule: BlockedRule = "hand_path"
    reflex_penalty: float = 1.0
    reflex_sigma: float = 0.5
    reflex_noise_cm: float = 0.0
    reflex_dropout: float = 0.0
    reflex_popsize: int | None = None
    reflex_trials: int | None = None
    reflex_keep: KeepRule = "best"

    def __post_init__(self) -> None:
        if self.stage not in STAGES:
            raise InvalidArgument(f"stage must be one of {STAGES}, got {self.stage!r}")
        check_mode(self.mode)
        check_joint_limits(self.joint_limits)
        object.__setattr__(self, "full_step_at", check_full_step_at(self.full_step_at))
        check_seed(self.seed)
        if self.stage == "secondary" and self.primary_path is None:
            raise InvalidArgument("the secondary stage needs primary_path (a primary network .npz)")
        positive = ("generations", "checkpoint_every", "max_moves", "workers", "trials_per_network")
        for name in (*positive, "polish_trials", "polish_select_trials", "polish_select_every"):
            _check_integer(name, getattr(self, name), 1)
        _check_integer("polish_generations", self.polish_generations, 0)
        _check_integer("reflex_generations", self.reflex_generations, 0)
        _check_integer("polish_popsize", self.polish_popsize, 2)
        if self.reflex_popsize is not None:
            _check_integer("reflex_popsize", self.reflex_popsize, 2)
        if self.evolve_moves is not None:
            _check_integer("evolve_moves", self.evolve_moves, 1)
            if self.stage != "primary":
                raise InvalidArgument(
                    "evolve_moves sets the primary stage's evolution budget: it must be None "
                    f"for the {self.stage} stage, got {self.evolve_moves!r}"
                )
        if self.reflex_trials is not None:
            _check_integer("reflex_trials", self.reflex_trials, 1)
        for name in ("polish_sigma", "reflex_sigma"):
            object.__setattr__(self, name, _check_number(name, getattr(self, name), "> 0"))
        for name in ("reflex_penalty", "polish_penalty", "reflex_noise_cm"):
            object.__setattr__(self, name, _check_number(name, getattr(self, name), ">= 0"))
        dropout = _check_number("reflex_dropout", self.reflex_dropout, ">= 0")
        if dropout >= 1.0:
            raise InvalidArgument(
                f"reflex_dropout must be a probability in [0, 1), got {dropout!r}"
            )
        object.__setattr__(self, "reflex_dropout", dropout)
        for name in ("reflex_blocked", "polish_far"):
            share = _check_number(name, getattr(self, name), ">= 0")
            if share > 1.0:
                raise InvalidArgument(f"{name} must be a share in [0, 1], got {share!r}")
            object.__setattr__(self, name, share)
        _check_integer("polish_far_moves", self.polish_far_moves, 1)
        if self.polish_far and self.stage != "primary":
            raise InvalidArgument(
                "polish_far draws the primary's long turns: it must be 0 for the "
                f"{self.stage} stage, got {self.polish_far!r}"
            )
        check_choice("reflex blocked-trial rule", self.reflex_blocked_rule, BLOCKED_RULES)
        check_choice("reflex keep rule", self.reflex_keep, KEEP_RULES)
        if self.reflex_generations and self.stage != "primary":
            raise InvalidArgument(
                "the reflex teaches primary networks: reflex_generations must be 0 for the "
                f"{self.stage} stage"
            )
        if self.reflex_sensors is not None:
            if not isinstance(self.reflex_sensors, str):
                raise InvalidArgument(
                    f"reflex_sensors must be a layout name or None, got {self.reflex_sensors!r}"
                )
            if self.reflex_generations:
                check_reflex_layout(self.reflex_layout, self.layout)
            else:
                self.reflex_layout  # noqa: B018 (validates the name)
        object.__setattr__(self, "input_scale", check_scale("input_scale", self.input_scale))
        object.__setattr__(self, "output_scale", check_scale("output_scale", self.output_scale))
        if not isinstance(self.common_trials, bool):
            raise InvalidArgument(
                f"common_trials must be True or False, got {self.common_trials!r}"
            )
        check_choice("select_on rule", self.select_on, SELECT_ON)
        if not isinstance(self.polish_dense, bool):
            raise InvalidArgument(f"polish_dense must be True or False, got {self.polish_dense!r}")
        if not isinstance(self.collision_voids, bool):
            raise InvalidArgument(
                f"collision_voids must be True or False, got {self.collision_voids!r}"
            )
        check_choice("fitness rule", self.fitness, FITNESS_RULES)
        penalty = self.collision_penalty
        if isinstance(penalty, bool) or not isinstance(penalty, int | float):
            raise InvalidArgument(f"collision_penalty must be a number >= 0, got {penalty!r}")
        if not (math.isfinite(penalty) and penalty >= 0.0):
            raise InvalidArgument(f"collision_penalty must be a number >= 0, got {penalty!r}")
        object.__setattr__(self, "collision_penalty", float(penalty))
        eps = self.fitness_eps_cm
        if (
            isinstance(eps, bool)
            or not isinstance(eps, int | float)
            or not (math.isfinite(eps) and eps > 0.0)
        ):
            raise InvalidArgument(f"fitness_eps_cm must be a number > 0 [cm], got {eps!r}")
        object.__setattr__(self, "fitness_eps_cm", float(eps))
        from oscar_kit.scene_gen import BENCHMARKS

        check_choice("scene set", self.scenes, ("paper", *sorted(BENCHMARKS)))
        layout = self.layout  # validates the layout name and the noise settings
        if self.params.n_units != layout.n_inputs + 7:
            if self.params.n_units != SANEParams().n_units:
                raise InvalidArgument(
                    f"params.n_units must be {layout.n_inputs + 7} for sensor layout "
                    f"{layout.name!r} ({layout.n_inputs} inputs, 7 outputs), got "
                    f"{self.params.n_units}"
                )
            object.__setattr__(
                self, "params", dataclasses.replace(self.params, n_units=layout.n_inputs + 7)
            )
        blocked = self.blocked_trials
        if isinstance(blocked, bool) or not isinstance(blocked, int) or blocked < 0:
            raise InvalidArgument(f"blocked_trials must be an integer >= 0, got {blocked!r}")
        if blocked and (not self.common_trials or blocked > self.trials_per_network):
            raise InvalidArgument(
                "blocked_trials needs common_trials and at most trials_per_network "
                f"({self.trials_per_network}) trials, got {blocked}"
            )

    def same_polish(self, other: dict[str, Any]) -> bool:
        """Whether a saved config has this one's polish settings (:meth:`same_run` ignores
        them)."""
        theirs = {**_LEGACY_DEFAULTS, **other}
        return all(theirs.get(k) == v for k, v in self.polish_settings().items())

    def extends_polish(self, other: dict[str, Any]) -> bool:
        """Whether a saved config's polish is this one's, or this one's cut short at a
        selection point (the same settings, fewer ``polish_generations``, a multiple of
        ``polish_select_every``): its checkpoint then continues into this one's polish."""
        return self._extends(other, self.polish_settings(), "polish_generations")

    def extends_reflex(self, other: dict[str, Any]) -> bool:
        """:meth:`extends_polish` for the reflex: the same polish, and the same reflex or this
        one's cut short at a selection point."""
        search = {k: v for k, v in self.reflex_settings().items() if k not in REFLEX_CHOICE_KNOBS}
        return self.same_polish(other) and self._extends(other, search, "reflex_generations")

    def _extends(self, other: dict[str, Any], mine: dict[str, Any], key: str) -> bool:
        theirs = {**_LEGACY_DEFAULTS, **other}
        done = theirs.get(key)
        if not isinstance(done, int) or not 0 < done <= mine[key]:
            return False
        at_selection = done == mine[key] or done % self.polish_select_every == 0
        return at_selection and all(theirs.get(k) == v for k, v in mine.items() if k != key)

    def polish_settings(self) -> dict[str, Any]:
        """The polish knobs and their values."""
        return {k: getattr(self, k) for k in POLISH_KNOBS}

    def same_reflex(self, other: dict[str, Any]) -> bool:
        """Whether a saved config has this one's reflex settings (and polish settings, which
        size the reflex and give it its start network)."""
        theirs = {**_LEGACY_DEFAULTS, **other}
        mine = self.reflex_settings()
        return self.same_polish(other) and all(theirs.get(k) == v for k, v in mine.items())

    def reflex_settings(self) -> dict[str, Any]:
        """The reflex knobs and their values, with the polish sizes it uses."""
        sizes = ("polish_trials", "polish_popsize", "polish_select_trials", "polish_select_every")
        return {k: getattr(self, k) for k in REFLEX_KNOBS + sizes}

    @property
    def reflex_candidates(self) -> int:
        """The reflex's CMA-ES candidates per generation (:attr:`reflex_popsize`, else
        :attr:`polish_popsize`)."""
        return self.polish_popsize if self.reflex_popsize is None else self.reflex_popsize

    @property
    def reflex_trial_count(self) -> int:
        """The reflex's common training trials per generation (:attr:`reflex_trials`, else
        :attr:`polish_trials`)."""
        return self.polish_trials if self.reflex_trials is None else self.reflex_trials

    @property
    def reflex_layout(self) -> SensorLayout:
        """The layout the reflex reads (:attr:`reflex_sensors` with the run's noise
        settings; the run's :attr:`layout` if ``None``)."""
        if self.reflex_sensors is None:
            return self.layout
        return self._noisy(get_layout(self.reflex_sensors))

    @property
    def step_limit_deg(self) -> float:
        """The evolving stage's step limit [deg]."""
        return PRIMARY_STEP_DEG if self.stage == "primary" else SECONDARY_STEP_DEG

    @property
    def layout(self) -> SensorLayout:
        """The networks' sensor layout: :attr:`sensors` with the run's noise settings (seeded
        by the run's seed)."""
        return self._noisy(get_layout(self.sensors))

    def _noisy(self, layout: SensorLayout) -> SensorLayout:
        """``layout`` with the run's noise settings (seeded by the run's seed)."""
        if self.sensor_noise_cm or self.sensor_dropout:
            layout = layout.replace(
                noise_cm=float(self.sensor_noise_cm),
                dropout=float(self.sensor_dropout),
                seed=self.seed,
            )
        return layout

    @property
    def moves_evolved(self) -> int:
        """The move budget of the run's own trials (:attr:`evolve_moves`, else
        :attr:`max_moves`)."""
        return self.max_moves if self.evolve_moves is None else self.evolve_moves

    @property
    def rules(self) -> ReachRules:
        """The evolving stage's rules as every network it saves records them (its own trials
        run them with :attr:`moves_evolved` moves)."""
        return ReachRules(
            self.mode,
            self.step_limit_deg,
            self.max_moves,
            self.joint_limits,
            self.layout,
            self.full_step_at,
        )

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
        # The polish runs after the SANE generations and checks its own checkpoint, so a
        # finished SANE run can be resumed with a polish added. A secondary's primary is the
        # same network wherever its file now lies: runs check it by its digest, not its path
        # (a copied or moved run folder resumes).
        ignored = (
            "generations",
            "checkpoint_every",
            "final_protocol",
            "workers",
            "ray_address",
            "primary_path",
        )
        for key in ignored + POLISH_KNOBS + REFLEX_KNOBS:
            mine.pop(key, None)
            theirs.pop(key, None)
        return mine == theirs
