"""``OscarReach-v0`` as a native Gymnasium vector env: N arms in lock-step on the batched world.

``gymnasium.make_vec("OscarReach-v0", num_envs=N, vectorization_mode="vector_entry_point")``
makes an :class:`OscarReachVectorEnv`. Its N sub-environments are N trials of one
:class:`~oscar_kit.reach.engine.Lockstep`, so one ``step`` moves all arms with one batched
kinematics, contact and sensor pass (the compiled hand-mode move where it applies) instead of N
separate envs. It returns what N :class:`~oscar_kit.env.OscarReachEnv` under
:class:`gymnasium.vector.SyncVectorEnv` return, observation for observation, reward for reward
and info for info (``tests/test_vector_env.py`` compares them):

* sub-environment ``i`` draws its trials from its own generator, seeded ``seed + i`` as
  ``SyncVectorEnv`` seeds its envs, with the single env's rules for placement, target and start
  (:func:`oscar_kit.env.draw_trial`);
* autoreset is Gymnasium's default, *next step*: the step after a sub-environment's episode
  ends resets it and returns its first observation with reward 0 and both flags false;
* infos are batched as ``SyncVectorEnv`` batches them (a ``_key`` mask per key).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from oscar_kit.collision import Mode
from oscar_kit.controller import decode_actions
from oscar_kit.env import SPLITS, draw_trial, observation_spaces
from oscar_kit.errors import ControllerError, InvalidArgument, check_choice
from oscar_kit.reach.engine import Lockstep
from oscar_kit.reach.results import row_distances
from oscar_kit.reach.rules import OUTCOMES, JointLimitRule, ReachRules, as_rules
from oscar_kit.robot import Oscar6
from oscar_kit.scene import paper_scenes
from oscar_kit.targets import paper_targets
from oscar_kit.task import ReachTask
from oscar_kit.world.model import KernelChoice, World

FloatArray = npt.NDArray[np.float64]


class OscarReachVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """N OSCAR-6 reach trials in lock-step (see the module docstring).

    Args:
        num_envs: Number of sub-environments N.
        mode: Collision mode, ``"hand"`` (paper) or ``"full_arm"``.
        split: Default target set, ``"train"`` or ``"test"``.
        max_moves: Moves before truncation.
        step_limit_deg: Step limit [deg] (5 primary, 1 secondary).
        robot: The arm (the default OSCAR-6 if omitted).
        joint_limits: The joint-limit rule, ``"saturate"`` or ``"end"``.
        rules: All the trial rules as one value; the single keywords change its fields.
        kernel: The move implementation (``"auto"``, ``"numpy"``, ``"compiled"``).
    """

    metadata = {  # noqa: RUF012  (Gymnasium declares it as a plain dict)
        "render_modes": [],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        mode: Mode | None = None,
        split: str = "train",
        max_moves: int | None = None,
        step_limit_deg: float | None = None,
        robot: Oscar6 | None = None,
        joint_limits: JointLimitRule | None = None,
        rules: ReachRules | None = None,
        kernel: KernelChoice = "auto",
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise InvalidArgument(f"num_envs must be a positive integer, got {num_envs!r}")
        self.num_envs = num_envs
        self.rules = as_rules(rules, mode, step_limit_deg, max_moves, joint_limits)
        check_choice("split", split, SPLITS)
        self.split = split
        self.robot = Oscar6() if robot is None else robot
        self._targets = paper_targets()
        self._scenes = paper_scenes()
        self._world = World(self.robot, self._scenes, kernel=kernel)
        self._tasks: dict[int, ReachTask] = {}
        single_obs, single_act = observation_spaces(self.rules.sensors)
        self.single_observation_space = single_obs
        self.single_action_space = single_act
        self.observation_space = batch_space(single_obs, num_envs)
        self.action_space = batch_space(single_act, num_envs)
        self._rngs: list[np.random.Generator] = []
        self._trials: Lockstep | None = None
        self._placement = np.zeros(num_envs, dtype=np.int64)
        self._target_index = np.zeros(num_envs, dtype=np.int64)
        self._d_start = np.ones(num_envs)
        self._d_prev = np.ones(num_envs)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._outcome: list[str | None] = [None] * num_envs

    # ------------------------------------------------------------------ trials
    def _task_for(self, placement: int) -> ReachTask:
        if placement not in self._tasks:
            self._tasks[placement] = ReachTask(
                self.robot, self._scenes[placement], rules=self.rules, kernel="numpy"
            )
        return self._tasks[placement]

    def _draw(
        self, envs: list[int], options: dict[str, Any] | None
    ) -> tuple[FloatArray, FloatArray]:
        """New trials for sub-environments ``envs``: their starts and targets."""
        starts, targets = [], []
        for i in envs:
            k, t, q, target = draw_trial(
                self._rngs[i], options, self._targets, self.split, self._task_for
            )
            self._placement[i], self._target_index[i] = k, t
            starts.append(q)
            targets.append(target)
        return np.array(starts).reshape(len(envs), self.robot.nq), np.array(targets).reshape(
            len(envs), 3
        )

    def _observe(self, envs: npt.NDArray[np.int64]) -> tuple[np.ndarray, FloatArray]:
        """Observations (float32) and hand-target distances [m] of sub-environments ``envs``."""
        trials = self._trials
        if trials is None:
            raise InvalidArgument("call reset() before step()")
        seen = trials.inputs_of(envs)
        return seen.vector.astype(np.float32), row_distances(seen.hand, seen.target)

    def _infos(self, distance: FloatArray, reward: FloatArray) -> dict[str, Any]:
        """The batched infos, as ``SyncVectorEnv`` batches the single env's."""
        trials = self._trials
        if trials is None:
            raise InvalidArgument("call reset() before step()")
        n = self.num_envs
        ones = np.ones(n, dtype=bool)
        safe = np.where(self._d_start > 0, self._d_start, 1.0)
        score = np.where(self._d_start > 0, (self._d_start - distance) / safe, 0.0)
        outcome = np.full(n, None, dtype=object)
        for i, o in enumerate(self._outcome):
            outcome[i] = o
        return {
            "placement": self._placement.copy(),
            "_placement": ones.copy(),
            "target_index": self._target_index.copy(),
            "_target_index": ones.copy(),
            "q": trials.configurations(),
            "_q": ones.copy(),
            "distance_cm": distance * 100.0,
            "_distance_cm": ones.copy(),
            "score": score,
            "_score": ones.copy(),
            "moves": trials.moves.copy(),
            "_moves": ones.copy(),
            "outcome": outcome,
            "_outcome": ones.copy(),
            "reward_terms": {"progress": reward.copy(), "_progress": ones.copy()},
            "_reward_terms": ones.copy(),
        }

    # ------------------------------------------------------------------ gymnasium
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a trial in every sub-environment; ``options`` as the single env takes them."""
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise InvalidArgument(
                    f"seed must be an int, None or {self.num_envs} seeds, got {len(seeds)}"
                )
        self._rngs = [seeding.np_random(s)[0] for s in seeds]
        envs = list(range(self.num_envs))
        starts, targets = self._draw(envs, options)
        self._trials = Lockstep(self._world, self.rules, starts, targets, self._placement.copy())
        obs, distance = self._observe(np.arange(self.num_envs))
        self._d_start, self._d_prev = distance.copy(), distance.copy()
        self._autoreset[:] = False
        self._outcome = [None] * self.num_envs
        return obs, self._infos(distance, np.zeros(self.num_envs))

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, FloatArray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One move of every sub-environment (autoreset on the step after an episode ends)."""
        trials = self._trials
        if trials is None:
            raise InvalidArgument("call reset() before step()")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 7) or not np.all(np.isfinite(a)):
            raise ControllerError(
                f"actions must be {self.num_envs} finite 7-vectors (design §4 order), got "
                f"shape {a.shape}",
                a,
            )
        n = self.num_envs
        reward = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        fresh = np.flatnonzero(self._autoreset)
        moving = np.flatnonzero(~self._autoreset)
        if len(moving):
            stop, dq = decode_actions(a[moving], self.rules.step_limit_rad, self.rules.full_step_at)
            order = trials.inputs().trial  # the running trials: the sub-environments moving
            if not np.array_equal(order, moving):
                raise InvalidArgument("the vector env's trials are out of step with its envs")
            trials.step(stop, dq)
            ended = moving[np.isin(moving, trials.running_trials, invert=True)]
            for i in ended.tolist():
                self._outcome[i] = OUTCOMES[int(trials.outcome[i])]
            truncated[ended] = trials.outcome[ended] == OUTCOMES.index("max_moves")
            terminated[ended] = ~truncated[ended]
        if len(fresh):
            starts, targets = self._draw(fresh.tolist(), None)
            trials.restart(fresh, starts, targets, self._placement[fresh])
            for i in fresh.tolist():
                self._outcome[i] = None
        obs, distance = self._observe(np.arange(n))
        if len(fresh):
            self._d_start[fresh] = distance[fresh]
            self._d_prev[fresh] = distance[fresh]
        if len(moving):
            start = self._d_start[moving]
            safe = np.where(start > 0, start, 1.0)
            progress = (self._d_prev[moving] - distance[moving]) / safe
            reward[moving] = np.where(start > 0, progress, 0.0)
            self._d_prev[moving] = distance[moving]
        self._autoreset = terminated | truncated
        return obs, reward, terminated, truncated, self._infos(distance, reward)


__all__ = ["OscarReachVectorEnv"]
