"""A motion-planner baseline that knows the scene: OMPL's RRT-Connect over joints 1-3.

At the start of each trial (:meth:`PlannerController.begin`, which :meth:`oscar_kit.ReachTask
.rollout` calls with the task) it plans in the space of the three controlled joints, within
their limits, from the start to an inverse-kinematics solution of the target
(:class:`oscar_kit.ik.ElbowArmIK`; every solution that is within the limits and collision-free
is a goal). Where none is (in full-arm mode a link may lie in the box or on the floor with the
hand on the target), it plans to the free solutions of the nearest hand positions within
``near_cm`` of the target instead (:func:`free_goals`). The validity checker is the task's
scene checked by python-fcl (:class:`oscar_kit.CollisionChecker`): by default under the task's
own collision mode (the whole arm in ``"full_arm"`` mode; the hand sphere in the paper's
``"hand"`` mode, where the planner is then the reference for what a controller that knows the
scene reaches under the paper's rule), or under a fixed ``collision_mode``. The simplified path
is then cut into moves of at most the step limit per joint, and the moves are checked with the
task's own rule (:meth:`oscar_kit.ReachTask.check_move`, whose sub-steps are finer than OMPL's
checks along an edge): a path that grazes an obstacle between OMPL's checks, or needs more
moves than the trial allows, is planned again (``attempts``). It sees every obstacle: the
upper reference for avoidance, as DLS (which sees none) is the lower.

Seeds: OMPL's random generator is process-wide and takes its seed once, before any planner
exists. The first :class:`PlannerController` of a process seeds it; trials evaluated in the same
order in a fresh process (as ``oscar-kit evaluate --baseline planner`` does) give the same
paths. Each plan stops at its first solution or at ``timeout_s``; a trial with no path that
passes after ``attempts`` plans stops at its start.

Needs ``pip install ompl`` (the ``planner`` extra).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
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

#: The shells searched around a target that no free configuration reaches [m]: half a
#: centimetre, then every centimetre out to ``near_m`` (:func:`free_goals`).
_SHELL_STEP_M = 0.01
_FIRST_SHELL_M = 0.005
#: Points per shell (:func:`sphere_directions`).
DIRECTIONS_PER_SHELL = 200


def sphere_directions(n: int) -> FloatArray:
    """``n`` unit vectors spread evenly over the sphere (a Fibonacci lattice), shape (n, 3)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InvalidArgument(f"the number of directions must be an integer >= 1, got {n!r}")
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def is_free(robot: Oscar6, checker: CollisionChecker, q_ctrl: FloatArray, base: FloatArray) -> bool:
    """Whether controlled-joint values ``q_ctrl`` [rad] (the other joints as in ``base``) are
    within the limits and touch nothing under ``checker``."""
    q = base.copy()
    q[list(robot.controlled)] = q_ctrl
    return bool(robot.within_limits(q)) and not checker.in_collision(q)


def free_goals(
    robot: Oscar6,
    checker: CollisionChecker,
    target: FloatArray,
    base_q: FloatArray,
    *,
    near_m: float = 0.10,
    directions: FloatArray | None = None,
    ik: ElbowArmIK | None = None,
) -> tuple[FloatArray, float]:
    """The collision-free configurations of the controlled joints nearest ``target``.

    First every inverse-kinematics solution of the target itself that is within the limits
    and free under ``checker`` (the other joints as in ``base_q``); if there is none, those of
    the points of the nearest shell around the target (radius 0.5 cm, then 1, 2, ... cm up to
    ``near_m``, :data:`DIRECTIONS_PER_SHELL` points each unless ``directions`` are given)
    that has any. The shells are a search, not a proof: a free pocket smaller than their
    spacing can be missed.

    Returns:
        The goals, shape (k, 3) [rad], and their hand's distance from the target [m] (0 at
        the target; ``inf`` with no goals when nothing within ``near_m`` is free).
    """
    solver = ElbowArmIK(robot) if ik is None else ik

    def free(point: FloatArray) -> list[FloatArray]:
        return [q for q in solver.solutions(point) if is_free(robot, checker, q, base_q)]

    goals = free(target)
    if goals:
        return np.array(goals), 0.0
    units = sphere_directions(DIRECTIONS_PER_SHELL) if directions is None else directions
    radius = _FIRST_SHELL_M
    while radius <= near_m + 1e-12:
        goals = [q for u in units for q in free(target + radius * u)]
        if goals:
            return np.array(goals), radius
        radius = _SHELL_STEP_M * (math.floor(radius / _SHELL_STEP_M + 1e-9) + 1)
    return np.zeros((0, 3)), math.inf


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
        attempts: Plan up to this many times until a path fits in the trial's moves
            (RRT-Connect's paths are feasible, not short) and its moves pass the task's own
            collision check (finer than OMPL's checks every ``resolution_deg``), keeping the
            passing path with the fewest moves; 1: the first path, if it passes.
        near_cm: Where no configuration with the hand on the target is free (in full-arm
            mode a link may be in the box or on the floor there), plan to the nearest free
            one within this distance of the target [cm] (:func:`free_goals`); 0: plan to the
            target or not at all.

    Attributes:
        history: One record per planned trial: ``solved``, ``no_goal`` (no configuration
            within ``near_cm`` of the target is within the limits and collision-free),
            ``goal_distance_cm`` (the planned goal's hand from the target; ``inf`` with no
            goal), ``attempts`` (the plans made), ``rejected`` (the paths whose moves the
            task's check refused), ``planning_time_s``, ``path_length_rad``
            (joint-space length of the executed path) and ``moves``.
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
        near_cm: float = 10.0,
        attempts: int = 5,
    ) -> None:
        check_positive(
            timeout_s=timeout_s, step_limit_deg=step_limit_deg, resolution_deg=resolution_deg
        )
        if isinstance(near_cm, bool) or not isinstance(near_cm, int | float):
            raise InvalidArgument(f"near_cm must be a number >= 0 [cm], got {near_cm!r}")
        if not (math.isfinite(near_cm) and near_cm >= 0.0):
            raise InvalidArgument(f"near_cm must be a finite number >= 0 [cm], got {near_cm!r}")
        self.near_m = float(near_cm) / 100.0
        if isinstance(attempts, bool) or not isinstance(attempts, int) or attempts < 1:
            raise InvalidArgument(f"attempts must be an integer >= 1, got {attempts!r}")
        self.attempts = attempts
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
        self._goal_distance_m = math.inf
        self._attempts = 0
        self._rejected = 0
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
        self._goal_distance_m = math.inf
        self._attempts = 0
        self._rejected = 0
        q0 = np.asarray(start_q, dtype=np.float64)

        def executes(path: FloatArray) -> bool:
            """Whether the path's moves pass the task's own check (its sub-steps are finer
            than OMPL's checks along an edge)."""
            here = q0
            for waypoint in self._cut(path):
                there = here.copy()
                there[self._ctrl] = waypoint
                if task.check_move(here, there)[0] is not None:
                    return False
                here = there
            return True

        path = self._plan(checker, q0, np.asarray(target), task.max_moves, executes)
        elapsed = time.perf_counter() - started
        self._moves = [] if path is None else self._cut(path)
        length = (
            0.0 if path is None else float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
        )
        self.history.append(
            {
                "solved": float(path is not None),
                "no_goal": float(self._no_goal),
                "goal_distance_cm": 100.0 * self._goal_distance_m,
                "attempts": float(self._attempts),
                "rejected": float(self._rejected),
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

    def _plan(
        self,
        checker: CollisionChecker,
        start_q: FloatArray,
        target: FloatArray,
        max_moves: int,
        executes: Callable[[FloatArray], bool],
    ) -> FloatArray | None:
        """Joint-space waypoints (k, 3) [rad] from the start to a goal, or ``None``: the
        first path that ``executes`` and fits in ``max_moves`` moves, else the shortest in
        moves of the ``attempts`` plans that execute."""
        ob, og, _ = _ompl()
        goals, self._goal_distance_m = free_goals(
            self.robot, checker, target, start_q, near_m=self.near_m, ik=self.ik
        )
        if not len(goals):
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
            return is_free(self.robot, checker, np.array([state[i] for i in range(n)]), start_q)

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
        best: FloatArray | None = None
        for attempt in range(self.attempts):
            if attempt:
                setup.clear()  # forget the last plan; start, goals and planner stay
            self._attempts += 1
            solved = setup.solve(self.timeout_s)
            if not solved or str(solved) != "Exact solution":
                continue
            setup.simplifySolution()
            states = setup.getSolutionPath().getStates()
            path = np.array([[s[i] for i in range(n)] for s in states])
            if not executes(path):
                self._rejected += 1
                continue
            if best is None or len(self._cut(path)) < len(self._cut(best)):
                best = path
            if len(self._cut(best)) <= max_moves:
                break
        return best

    def _cut(self, path: FloatArray) -> list[FloatArray]:
        """The path as moves of at most the step limit per joint (the waypoints after each)."""
        moves: list[FloatArray] = []
        for a, b in itertools.pairwise(path):
            k = max(1, math.ceil(float(np.max(np.abs(b - a))) / self.step_limit_rad - 1e-9))
            moves.extend(a + (b - a) * (j / k) for j in range(1, k + 1))
        return moves


__all__ = ["DIRECTIONS_PER_SHELL", "PlannerController", "free_goals", "sphere_directions"]
