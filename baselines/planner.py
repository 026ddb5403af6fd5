"""A motion-planner baseline that knows the scene: OMPL's RRT-Connect over joints 1-3.

At the start of each trial (:meth:`PlannerController.begin`, which :meth:`oscar_kit.ReachTask
.rollout` calls with the task) it plans in the space of the three controlled joints, within
their limits, from the start to an inverse-kinematics solution of the target
(:class:`oscar_kit.ik.ElbowArmIK`; every solution that is within the limits and collision-free
is a goal), with the task's scene checked by python-fcl (:class:`oscar_kit.CollisionChecker`)
as the validity checker: by default under the task's own collision mode (the whole arm in
``"full_arm"`` mode; the hand sphere in the paper's ``"hand"`` mode, where the planner is then
the reference for what a controller that knows the scene reaches under the paper's rule), or
under a fixed ``collision_mode``. The
simplified path is then cut into moves of at most the step limit per joint and executed under
the task's own rules, so a path that grazes an obstacle between OMPL's checks still counts as a
collision. It sees every obstacle: the upper reference for avoidance, as DLS (which sees none)
is the lower.

Seeds: OMPL's random generator is process-wide and takes its seed once, before any planner
exists. The first :class:`PlannerController` of a process seeds it; trials evaluated in the same
order in a fresh process (as ``oscar-kit evaluate --baseline planner`` does) give the same
paths. Planning stops at the first solution or at ``timeout_s``; a trial whose planning timed
out without a solution stops at its start.

Needs ``pip install ompl`` (the ``planner`` extra).
"""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import CollisionChecker, Mode, check_mode
from oscar_kit.controller import PRIMARY_STEP_DEG, Action, Observation
from oscar_kit.errors import DependencyNotInstalled, InvalidArgument, check_positive
from oscar_kit.ik import ElbowArmIK
from oscar_kit.robot import Oscar6

FloatArray = npt.NDArray[np.float64]

_SEED: list[int] = []


def _ompl() -> tuple[Any, Any, Any]:
    """OMPL's base, geometric and util modules, quiet (nothing on stdout)."""
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as exc:
        raise DependencyNotInstalled(
            "the planner baseline needs OMPL: pip install ompl (or 'oscar_kit[planner]')"
        ) from exc
    ou.setLogLevel(ou.LOG_NONE)
    return ob, og, ou


class PlannerController:
    """RRT-Connect in joint space with the task's collision model (or a fixed one).

    Args:
        robot: The arm (the default OSCAR-6 if omitted); it must suit :class:`ElbowArmIK`.
        timeout_s: Planning time per trial [s].
        seed: Seed of OMPL's process-wide random generator (see the module docstring).
        step_limit_deg: Largest step of a joint per executed move [deg].
        resolution_deg: Joint-space spacing of OMPL's validity checks along an edge [deg].
        collision_mode: The collision model the planner plans against: ``None`` (the task's
            mode), ``"full_arm"`` or ``"hand"``.

    Attributes:
        history: One record per planned trial: ``solved``, ``no_goal`` (no inverse-kinematics
            solution of the target is within the limits and collision-free), ``planning_time_s``,
            ``path_length_rad`` (joint-space length of the executed path) and ``moves``.
    """

    name = "planner"

    def __init__(
        self,
        robot: Oscar6 | None = None,
        *,
        timeout_s: float = 1.0,
        seed: int = 0,
        step_limit_deg: float = PRIMARY_STEP_DEG,
        resolution_deg: float = 1.0,
        collision_mode: str | None = None,
    ) -> None:
        check_positive(
            timeout_s=timeout_s, step_limit_deg=step_limit_deg, resolution_deg=resolution_deg
        )
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise InvalidArgument(f"seed must be an integer >= 0, got {seed!r}")
        self.collision_mode: Mode | None = (
            None if collision_mode is None else check_mode(collision_mode)
        )
        self.robot = Oscar6() if robot is None else robot
        self.ik = ElbowArmIK(self.robot)
        self.timeout_s = float(timeout_s)
        self.step_limit_deg = float(step_limit_deg)
        self.step_limit_rad = math.radians(step_limit_deg)
        self.resolution_rad = math.radians(resolution_deg)
        self._ctrl = list(self.robot.controlled)
        self._checkers: dict[tuple[int, str], CollisionChecker] = {}
        self._moves: list[FloatArray] = []
        self._no_goal = False
        self.history: list[dict[str, float]] = []
        _, _, ou = _ompl()
        if not _SEED:
            ou.RNG.setSeed(seed)
            _SEED.append(seed)
        elif _SEED[0] != seed:
            raise InvalidArgument(
                f"OMPL's random generator is process-wide and was seeded with {_SEED[0]}; "
                f"a planner with seed {seed} needs a fresh process"
            )

    # ------------------------------------------------------------------ trial
    def reset(self) -> None:
        """Forget the last trial's path."""
        self._moves = []

    def begin(self, task: Any, start_q: FloatArray, target: FloatArray) -> None:
        """Plan the trial (``task`` is the :class:`oscar_kit.ReachTask` about to run it)."""
        checker = self._checker(task.scene, self.collision_mode or task.mode)
        started = time.perf_counter()
        self._no_goal = False
        path = self._plan(checker, np.asarray(start_q, dtype=np.float64), np.asarray(target))
        elapsed = time.perf_counter() - started
        self._moves = [] if path is None else self._cut(path)
        length = (
            0.0 if path is None else float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
        )
        self.history.append(
            {
                "solved": float(path is not None),
                "no_goal": float(self._no_goal),
                "planning_time_s": elapsed,
                "path_length_rad": length,
                "moves": float(len(self._moves)),
            }
        )

    def act(self, observation: Observation) -> Action:
        """The next move of the planned path, or stop when it is done (or there is none)."""
        if not self._moves:
            return Action.halt(len(self._ctrl))
        goal = self._moves.pop(0)
        q = np.asarray(observation.q)[self._ctrl]
        dq = np.clip(goal - q, -self.step_limit_rad, self.step_limit_rad)
        return Action(dq)

    # ------------------------------------------------------------------ planning
    def _checker(self, scene: Any, mode: Mode) -> CollisionChecker:
        key = (id(scene), mode)
        if key not in self._checkers:
            self._checkers[key] = CollisionChecker(self.robot, scene, mode=mode)
        return self._checkers[key]

    def _free(self, checker: CollisionChecker, q_ctrl: FloatArray, base: FloatArray) -> bool:
        q = base.copy()
        q[self._ctrl] = q_ctrl
        return bool(self.robot.within_limits(q)) and not checker.in_collision(q)

    def _plan(
        self, checker: CollisionChecker, start_q: FloatArray, target: FloatArray
    ) -> FloatArray | None:
        """Joint-space waypoints (k, 3) [rad] from the start to a goal, or ``None``."""
        ob, og, _ = _ompl()
        goals = [g for g in self.ik.solutions(target) if self._free(checker, g, start_q)]
        if not goals:
            self._no_goal = True
            return None
        lo, hi = self.robot.lower[self._ctrl], self.robot.upper[self._ctrl]
        space = ob.RealVectorStateSpace(len(self._ctrl))
        bounds = ob.RealVectorBounds(len(self._ctrl))
        for i in range(len(self._ctrl)):
            bounds.setLow(i, float(lo[i]))
            bounds.setHigh(i, float(hi[i]))
        space.setBounds(bounds)
        setup = og.SimpleSetup(space)
        n = len(self._ctrl)

        def valid(state: Any) -> bool:
            return self._free(checker, np.array([state[i] for i in range(n)]), start_q)

        setup.setStateValidityChecker(valid)
        info = setup.getSpaceInformation()
        info.setStateValidityCheckingResolution(self.resolution_rad / space.getMaximumExtent())
        start = space.allocState()
        for i, v in enumerate(start_q[self._ctrl]):
            start[i] = float(v)
        setup.setStartState(start)
        goal_states = ob.GoalStates(info)
        for g in goals:
            state = space.allocState()
            for i, v in enumerate(g):
                state[i] = float(v)
            goal_states.addState(state)
        setup.setGoal(goal_states)
        setup.setPlanner(og.RRTConnect(info))
        solved = setup.solve(self.timeout_s)
        if not solved or str(solved) != "Exact solution":
            return None
        setup.simplifySolution()
        states = setup.getSolutionPath().getStates()
        return np.array([[s[i] for i in range(n)] for s in states])

    def _cut(self, path: FloatArray) -> list[FloatArray]:
        """The path as moves of at most the step limit per joint (the waypoints after each)."""
        moves: list[FloatArray] = []
        for a, b in itertools.pairwise(path):
            k = max(1, math.ceil(float(np.max(np.abs(b - a))) / self.step_limit_rad - 1e-9))
            moves.extend(a + (b - a) * (j / k) for j in range(1, k + 1))
        return moves


__all__ = ["PlannerController"]
