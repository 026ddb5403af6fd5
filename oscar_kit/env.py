"""``OscarReach-v0``: the paper's reach task as a Gymnasium environment.

Importing this module registers ``OscarReach-v0``. One episode is one trial of
:class:`~oscar_kit.task.ReachTask`:

* observation, ``Box(9,)`` float32: target − hand [cm] capped to ±10, then the six proximity
  sensors [cm] (world −x, +x, −y, +y, +z, −z), range 0..10; under another sensor layout
  (``rules.sensors``) ``Box(3 + sensors,)``, the layout's sensors in its order, and under a
  layout with ``joint_inputs`` the three controlled joints' angles [rad] after them, and
  under one with ``bias_input`` the constant ``controller.BIAS_INPUT`` last;
* action, ``Box(7,)`` float32, design §4 order ``[dir1, mag1, dir2, mag2, dir3, mag3, override]``:
  joint *i* moves by ``sign(dir_i) * mag_i * step_limit`` (``dir`` in [-1, 1], ``mag`` in
  [0, 1]); ``override > 0`` stops the arm without moving (activations within
  ``controller.DEAD_BAND`` of 0 count as 0);
* reward: the change in score, ``(d_prev - d_now) / d_start``, so the rewards of an episode sum
  to its score; ``info["reward_terms"]`` holds the terms (they sum to the reward);
* terminated when the controller stops or a move is refused as illegal or colliding (the arm
  stays at its last legal configuration), truncated after ``max_moves`` moves.

``reset(seed=..., options={"placement": k, "target": i, "split": "train" | "test",
"start_q": q})`` fixes any of the trial's parts; the rest are drawn from the environment's
generator.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from oscar_kit.collision import Mode
from oscar_kit.controller import BIAS_INPUT, decode_action
from oscar_kit.errors import InvalidArgument, InvalidPlacement, InvalidTarget, check_choice
from oscar_kit.reach.engine import Lockstep
from oscar_kit.reach.results import row_distances
from oscar_kit.reach.rules import OUTCOMES, JointLimitRule, ReachRules, as_rules
from oscar_kit.robot import Oscar6
from oscar_kit.scene import N_PAPER_PLACEMENTS, paper_scene
from oscar_kit.targets import Targets, paper_targets
from oscar_kit.task import ReachTask
from oscar_kit.world.layout import PAPER_LAYOUT, SensorLayout

FloatArray = npt.NDArray[np.float64]
ENV_ID = "OscarReach-v0"
SPLITS = ("train", "test")
_OPTION_KEYS = ("placement", "target", "split", "start_q")


class OscarReachEnv(gym.Env[np.ndarray, np.ndarray]):
    """The OSCAR-6 reach task (see the module docstring).

    Args:
        mode: Collision mode, ``"hand"`` (paper) or ``"full_arm"``.
        split: Default target set, ``"train"`` or ``"test"``.
        max_moves: Moves before truncation.
        step_limit_deg: Step limit [deg] (5 primary, 1 secondary).
        robot: The arm (the default OSCAR-6 if omitted).
        joint_limits: The joint-limit rule, ``"saturate"`` (default: joints stop at their
            limits) or ``"end"`` (a move past a limit ends the episode as illegal); replay an
            evolved network under its own rule (``net.joint_limits``).
        rules: All the trial rules as one value (``net.rules`` replays a network under the
            rules it was evolved with); the single keywords above change its fields.
    """

    metadata = {"render_modes": []}  # noqa: RUF012  (Gymnasium declares it as a plain dict)

    def __init__(
        self,
        mode: Mode | None = None,
        split: str = "train",
        max_moves: int | None = None,
        step_limit_deg: float | None = None,
        robot: Oscar6 | None = None,
        joint_limits: JointLimitRule | None = None,
        rules: ReachRules | None = None,
    ) -> None:
        self.rules = as_rules(rules, mode, step_limit_deg, max_moves, joint_limits)
        self.mode: Mode = self.rules.mode
        self.joint_limits: JointLimitRule = self.rules.joint_limits
        check_choice("split", split, SPLITS)
        self.split = split
        self.robot = Oscar6() if robot is None else robot
        self.max_moves = self.rules.max_moves
        self.step_limit_deg = self.rules.step_limit_deg
        self._targets = paper_targets()
        self._tasks: dict[int, ReachTask] = {}
        self.observation_space, self.action_space = observation_spaces(self.rules.sensors)
        self._task: ReachTask | None = None
        self._trial: Lockstep | None = None
        self._q = self.robot.neutral()
        self._target = np.zeros(3)
        self._d_start = 1.0
        self._d_prev = 1.0
        self._moves = 0
        self._placement = 0
        self._target_index = 0

    def _task_for(self, placement: int) -> ReachTask:
        if placement not in self._tasks:
            self._tasks[placement] = ReachTask(self.robot, paper_scene(placement), rules=self.rules)
        return self._tasks[placement]

    def _observation(self) -> tuple[np.ndarray, float]:
        """The observation (float32) and the hand-target distance [m] now."""
        trial = self._trial
        if trial is None:
            raise InvalidArgument("call reset() before step()")
        seen = trial.inputs_of([0])
        distance = row_distances(seen.hand, seen.target)[0]
        return seen.vector[0].astype(np.float32), float(distance)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a trial; ``options`` may fix placement, target index, split and start."""
        super().reset(seed=seed)
        k, i, q, target = draw_trial(
            self.np_random, options, self._targets, self.split, self._task_for
        )
        task = self._task_for(k)
        self._task, self._placement, self._target_index = task, k, i
        self._q = q.copy()
        self._target = target.copy()
        self._trial = Lockstep(
            task.world, task.rules, q[None, :], self._target[None, :], np.zeros(1, np.int64)
        )
        self._moves = 0
        vector, distance = self._observation()
        self._d_start = self._d_prev = distance
        return vector, self._info(distance, outcome=None, reward=0.0)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One move (see the module docstring)."""
        task, trial = self._task, self._trial
        if task is None or trial is None:
            raise InvalidArgument("call reset() before step()")
        if not trial.running:
            raise InvalidArgument("the episode has ended: call reset() before step()")
        decoded = decode_action(action, task.step_limit_rad, task.rules.full_step_at)
        trial.step(np.array([decoded.stop]), np.asarray(decoded.dq, np.float64)[None, :])
        outcome: str | None = None
        if not trial.running:
            outcome = OUTCOMES[int(trial.outcome[0])]
        self._q = trial.configurations()[0]
        self._moves = int(trial.moves[0])
        vector, d_now = self._observation()
        progress = (self._d_prev - d_now) / self._d_start if self._d_start > 0 else 0.0
        self._d_prev = d_now
        truncated = outcome == "max_moves"
        terminated = outcome is not None and not truncated
        return vector, float(progress), terminated, truncated, self._info(d_now, outcome, progress)

    def _info(self, distance_m: float, outcome: str | None, reward: float) -> dict[str, Any]:
        score = (self._d_start - distance_m) / self._d_start if self._d_start > 0 else 0.0
        return {
            "placement": self._placement,
            "target_index": self._target_index,
            "q": np.array(self._q),
            "distance_cm": distance_m * 100.0,
            "score": score,
            "moves": self._moves,
            "outcome": outcome,
            "reward_terms": {"progress": reward},
        }


def observation_spaces(layout: SensorLayout | None = None) -> tuple[spaces.Box, spaces.Box]:
    """The observation and action spaces of one arm (see the module docstring); the
    observation has the layout's ``n_inputs`` entries (9 for the paper's)."""
    layout = PAPER_LAYOUT if layout is None else layout
    n, j, b = layout.n_sensors, layout.n_joint_inputs, int(layout.bias_input)
    low = np.array(
        [-layout.offset_cap_cm] * 3 + [0.0] * n + [-np.pi] * j + [BIAS_INPUT] * b, dtype=np.float32
    )
    high = np.array(
        [layout.offset_cap_cm] * 3 + [layout.range_cm] * n + [np.pi] * j + [BIAS_INPUT] * b,
        dtype=np.float32,
    )
    actions = spaces.Box(
        np.array([-1, 0, -1, 0, -1, 0, -1], dtype=np.float32),
        np.ones(7, dtype=np.float32),
        dtype=np.float32,
    )
    return spaces.Box(low, high, dtype=np.float32), actions


def draw_trial(
    rng: np.random.Generator,
    options: dict[str, Any] | None,
    targets: Targets,
    split: str,
    task_for: Callable[[int], ReachTask],
) -> tuple[int, int, FloatArray, FloatArray]:
    """One trial of the env: ``(placement, target index, start, target)``.

    ``options`` may fix ``placement``, ``target`` (an index), ``split`` and ``start_q``; the rest
    is drawn from ``rng``: placement and target until the target keeps the obstacle margin,
    then a start (:meth:`ReachTask.sample_start`).
    """
    options = dict(options or {})
    unknown = set(options) - set(_OPTION_KEYS)
    if unknown:
        raise InvalidArgument(f"unknown reset options {sorted(unknown)}; valid: {_OPTION_KEYS}")
    split = options.get("split", split)
    check_choice("split", split, SPLITS)
    pool = targets.train if split == "train" else targets.test
    placement = options.get("placement")
    if placement is not None and (
        isinstance(placement, bool)
        or not isinstance(placement, int | np.integer)
        or not 0 <= placement < N_PAPER_PLACEMENTS
    ):
        raise InvalidPlacement(placement, N_PAPER_PLACEMENTS)
    index = options.get("target")
    if index is not None and (
        isinstance(index, bool)
        or not isinstance(index, int | np.integer)
        or not 0 <= index < len(pool)
    ):
        raise InvalidTarget(index, len(pool))
    for _ in range(1000):
        k = int(rng.integers(N_PAPER_PLACEMENTS)) if placement is None else int(placement)
        i = int(rng.integers(len(pool))) if index is None else int(index)
        task = task_for(k)
        if task.valid_target(pool[i]):
            break
        if placement is not None and index is not None:
            raise InvalidArgument(
                f"target {i} of the {split} set lies within the obstacle margin of "
                f"placement {k}; choose another target or placement"
            )
    start = options.get("start_q")
    if start is None:
        q = task.sample_start(rng)
    else:
        q, _ = task.validate_start(start, pool[i])
    return k, i, q, pool[i].copy()


def register() -> None:
    """Register ``OscarReach-v0`` with Gymnasium, with its native vector env (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="oscar_kit.env:OscarReachEnv",
            vector_entry_point="oscar_kit.vector_env:OscarReachVectorEnv",
        )


register()

__all__ = ["ENV_ID", "SPLITS", "OscarReachEnv", "draw_trial", "observation_spaces", "register"]
