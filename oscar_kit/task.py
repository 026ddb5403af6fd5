"""The paper's reach task (Moriarty & Miikkulainen 1996, §5.1; design §5).

One trial: the arm starts in a legal, collision-free configuration, a controller moves the
controlled joints (at most the stage's step limit per joint per move) until one of

1. the controller stops the arm (``"stopped"``),
2. a move would leave the joint limits or put the arm below the floor (``"illegal"``),
3. a move would hit an obstacle, or in full-arm mode another link (``"collision"``),
4. ``max_moves`` (40) moves have been made (``"max_moves"``).

A move that would be illegal or collide is not made: the last legal configuration is the final
one. The trial's score is the fraction of the start distance covered,
``(d_start - d_final) / d_start``; distances are reported in cm.

Joint limits (``joint_limits``): by default (``"saturate"``) a controlled joint that a move
would take past its limit stops at the limit and the trial goes on, as an arm's servo loop
does; the floor (and, in full-arm mode, obstacles and self-contact) stays illegal. The paper
names only the floor as an example of an illegal position, and its networks cannot sense joint
angles; ``docs/evolution_findings.md`` measures what the strict reading costs them. That strict
reading, a move past a limit is illegal and ends the trial, stays available as ``"end"``.

Motion between moves: ``"hand"`` mode checks the end configuration of each move (as the
paper). ``"full_arm"`` mode checks intermediate configurations along the joint-space segment so
that no point of the arm moves more than 1 cm between two checks, so a link cannot tunnel
through a box.

Where the rules are written: this module is the per-arm view. :class:`ReachTask` runs a batch
of one through the move loop of :mod:`oscar_kit.reach.engine`, whose move rule is
:mod:`oscar_kit.world.motion`, whose sensors are :mod:`oscar_kit.world.sensors`, and whose
settings are one :class:`~oscar_kit.reach.rules.ReachRules`. Change a rule there, once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import CollisionChecker, Contact, Mode
from oscar_kit.controller import (
    Action,
    Controller,
    Observation,
    validate_action,
)
from oscar_kit.errors import InvalidArgument, as_float_array
from oscar_kit.reach.engine import Lockstep, check_starts
from oscar_kit.reach.episode import Episode
from oscar_kit.reach.rules import (
    CODE_ILLEGAL,
    DEFAULT_JOINT_LIMITS,
    JOINT_LIMIT_RULES,
    MAX_MOVES,
    OUTCOMES,
    JointLimitRule,
    Outcome,
    ReachRules,
    as_rules,
    check_joint_limits,
    replay_rules,
)
from oscar_kit.reach.starts import (
    OBSTACLE_MARGIN_M,
    START_BLOCK,
    START_JOINT1_RAD,
    draw_starts,
)
from oscar_kit.robot import Oscar6
from oscar_kit.scene import Scene
from oscar_kit.targets import check_targets, in_reach_space
from oscar_kit.world.layout import NoiseStream
from oscar_kit.world.model import KernelChoice, World
from oscar_kit.world.motion import ALLOWED, SUBSTEP_M, apply_moves

FloatArray = npt.NDArray[np.float64]

_SCENE0 = np.zeros(1, dtype=np.int64)


class ReachTask:
    """The reach task in one scene: a batch of one over :class:`~oscar_kit.reach.engine.Lockstep`.

    Args:
        robot: The arm.
        scene: Obstacles and floor.
        mode: Collision mode, ``"hand"`` (paper) or ``"full_arm"``.
        max_moves: Largest number of moves per trial.
        step_limit_deg: Largest step of a controlled joint per move [deg] (5 primary, 1
            secondary).
        checker: A prebuilt checker for ``robot``, ``scene`` and ``mode`` (built if omitted).
        joint_limits: ``"saturate"`` (default): joints stop at their limits and the trial goes
            on; ``"end"``: a move past a joint limit is illegal (module docstring).
        rules: All four settings as one :class:`~oscar_kit.reach.rules.ReachRules` (the
            primary hand-mode rules if omitted); the single keywords above change its fields.
        kernel: The move implementation (:class:`~oscar_kit.world.model.World`): ``"auto"``
            (compiled in hand mode where it applies; the same results), ``"numpy"`` or
            ``"compiled"``.
    """

    def __init__(
        self,
        robot: Oscar6,
        scene: Scene,
        mode: Mode | None = None,
        max_moves: int | None = None,
        step_limit_deg: float | None = None,
        *,
        checker: CollisionChecker | None = None,
        joint_limits: JointLimitRule | None = None,
        rules: ReachRules | None = None,
        kernel: KernelChoice = "auto",
    ) -> None:
        self.robot = robot
        self.scene = scene
        self.rules = as_rules(rules, mode, step_limit_deg, max_moves, joint_limits)
        self.mode: Mode = self.rules.mode
        self.joint_limits: JointLimitRule = self.rules.joint_limits
        self.max_moves = self.rules.max_moves
        self.step_limit_deg = self.rules.step_limit_deg
        self.step_limit_rad = self.rules.step_limit_rad
        if checker is None:
            checker = CollisionChecker(robot, scene, mode=self.mode)
        elif checker.mode != self.mode or checker.scene is not scene or checker.robot is not robot:
            raise InvalidArgument("checker must be built for the same robot, scene and mode")
        self.checker = checker
        self.world = World(robot, [scene], checkers={self.mode: [checker]}, kernel=kernel)
        self._motion = self.world.motion(self.mode)
        self.controlled = list(robot.controlled)
        self._ctrl = np.array(self.controlled, dtype=np.int64)
        self._full: CollisionChecker | None = checker if self.mode == "full_arm" else None
        self._lower = robot.lower[self.controlled].copy()
        self._upper = robot.upper[self.controlled].copy()

    @property
    def lever_arms_m(self) -> FloatArray | None:
        """Per controlled joint, the bound [m] :meth:`substeps` uses (``None`` in hand mode)."""
        lever = self._motion.lever_arms_m
        return None if lever is None else lever.copy()

    # ------------------------------------------------------------------ rules (batches of one)
    def observe(self, q: FloatArray, target: FloatArray, move: int) -> Observation:
        """The observation at configuration ``q`` (the rules' sensor layout, noise-free)."""
        q_ro = np.array(q, dtype=np.float64)
        q_ro.setflags(write=False)
        poses = self.world.contacts(self.mode).body_poses(q_ro[None, :], camera=True)
        hand = poses.translation[0, self.world.contacts(self.mode).hand_body()].copy()
        layout = self.rules.sensors.without_noise().range_sensors()
        if layout.is_paper:
            sensors = self.world.sensors.read_cm(hand[None, :], _SCENE0)[0]
        else:
            arm = self.world.contacts("full_arm").body_poses(q_ro[None, :])
            sensors = layout.encode(
                self.world.layout_sensors(layout).read_cm(
                    arm.rotation, arm.translation, arm.half_axis, _SCENE0
                )[0]
            )
        rotation = poses.camera_rotation
        if rotation is None:  # body_poses(camera=True) always has it
            raise InvalidArgument("camera rotations are needed for the target offset")
        joints = q_ro[self._ctrl] if self.rules.sensors.joint_inputs else np.empty(0)
        return Observation(
            q_ro,
            hand,
            target,
            sensors,
            move,
            np.asfortranarray(rotation[0]),
            joints,
            self.rules.sensors.offset_cap,
            self.rules.sensors.bias_input,
            self.rules.sensors.offset_cap_cm,
        )

    def apply(self, q: FloatArray, dq: FloatArray) -> FloatArray:
        """The configuration a move of the controlled joints by ``dq`` [rad] asks for: ``q`` plus
        ``dq``, with each joint stopped at its limit under the ``"saturate"`` rule."""
        step = np.asarray(dq, dtype=np.float64)[None, :]
        q_from = np.asarray(q, dtype=np.float64)[None, :]
        return apply_moves(q_from, step, self._ctrl, self._lower, self._upper, self.joint_limits)[0]

    def substeps(self, dq: FloatArray) -> int:
        """Number of checks along a move of the controlled joints by ``dq`` [rad]."""
        q_from = np.zeros((1, self.robot.nq))
        q_to = q_from.copy()
        q_to[0, self._ctrl] = dq
        return int(self._motion.substeps(q_from, q_to)[0])

    def check_move(
        self, q_from: FloatArray, q_to: FloatArray
    ) -> tuple[Outcome | None, FloatArray | None, tuple[Contact, ...]]:
        """Whether moving from ``q_from`` to ``q_to`` is allowed.

        Returns ``(None, None, ())`` for an allowed move, else the outcome (``"illegal"`` or
        ``"collision"``), the refused configuration and its contacts.
        """
        a = np.asarray(q_from, dtype=np.float64)[None, :]
        b = np.asarray(q_to, dtype=np.float64)[None, :]
        contacts = self._motion.contacts
        poses_from = contacts.body_poses(a) if self.mode == "full_arm" else None
        code = int(self._motion.check(a, b, poses_from, contacts.body_poses(b), _SCENE0)[0])
        if code == ALLOWED:
            return None, None, ()
        blocked = self._motion.refused_configuration(a[0], b[0], 0)
        touching: tuple[Contact, ...] = ()
        if self.robot.within_limits(blocked):
            touching = self.checker.check(blocked).contacts
        outcome: Outcome = "illegal" if code == CODE_ILLEGAL else "collision"
        return outcome, blocked, touching

    def validate_start(
        self, start_q: npt.ArrayLike, target: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """Validate a start configuration and target; raise with what is wrong."""
        q = self.robot.validate_q(start_q)
        t = as_float_array(target, "target [m]")
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise InvalidArgument(f"target must be 3 finite numbers [m], got {target!r}")
        check_targets(t)
        check_starts(self.world, self.rules, q[None, :], _SCENE0)
        return q.copy(), t

    # ------------------------------------------------------------------ trial
    def rollout(
        self,
        controller: Controller | Callable[[Observation], Action],
        start_q: npt.ArrayLike,
        target: npt.ArrayLike,
        *,
        noise: NoiseStream | None = None,
    ) -> Episode:
        """Run one trial and return its :class:`Episode`.

        ``noise``: the sensor noise the trial continues (a stream of one: a secondary stage
        reading on in its pair's trial, as the rollout back-ends run it); ``None``: its own.

        The controller's ``reset()`` (if it has one) is called first, then its
        ``begin(task, start_q, target)`` (if it has one) with this task, so that a controller
        that plans, such as the ``planner`` baseline, knows the scene of the trial.

        Raises:
            InvalidConfiguration: The start is out of limits or in collision.
            ControllerError: The controller returned a malformed action.
        """
        q = self.robot.validate_q(start_q)
        target_m = as_float_array(target, "target [m]")
        if target_m.shape != (3,) or not np.all(np.isfinite(target_m)):
            raise InvalidArgument(f"target must be 3 finite numbers [m], got {target!r}")
        check_targets(target_m)
        trial = Lockstep(
            self.world, self.rules, q[None, :], target_m[None, :], _SCENE0, record=True, noise=noise
        )
        act = controller.act if hasattr(controller, "act") else controller
        reset = getattr(controller, "reset", None)
        if callable(reset):
            reset()
        begin = getattr(controller, "begin", None)
        if callable(begin):  # a controller that plans gets the task, the start and the target
            begin(self, q.copy(), target_m.copy())
        n_ctrl = len(self.controlled)
        halt = np.zeros((1, n_ctrl))
        while trial.running:
            seen = trial.inputs()
            q_ro = np.array(seen.q[0])
            q_ro.setflags(write=False)
            obs = Observation(
                q_ro,
                seen.hand[0].copy(),
                target_m,
                seen.sensors_cm[0],
                int(seen.moves[0]),
                np.asfortranarray(seen.camera_rotation[0]),
                seen.joints_rad[0].copy(),
                self.rules.sensors.offset_cap,
                self.rules.sensors.bias_input,
                self.rules.sensors.offset_cap_cm,
            )
            action = validate_action(act(obs), n_ctrl, self.step_limit_rad)
            if action.stop:
                trial.step(np.ones(1, dtype=bool), halt)
            else:
                trial.step(np.zeros(1, dtype=bool), np.asarray(action.dq, np.float64)[None, :])
        return trial.episodes()[0]

    # ------------------------------------------------------------------ starts
    def valid_target(self, target: npt.ArrayLike) -> bool:
        """Whether a target keeps the obstacle margin (hand radius + 2 cm) in this scene."""
        return self.scene.obstacle_distance(target) >= OBSTACLE_MARGIN_M

    def sample_start(self, rng: np.random.Generator, max_tries: int = 100_000) -> FloatArray:
        """A random legal start: joint 1 within ±90°, joints 2-3 within limits, others 0.

        The start hand lies in the reach space of the targets (:func:`in_reach_space`: height,
        radius and the 180° sector), the configuration is free for the whole arm (no link in an
        obstacle, below the floor or in another link, whatever the task's mode), and the hand
        keeps the obstacle margin from every obstacle. Candidates are drawn one at a time with
        ``rng.uniform`` over the joint ranges until one passes.
        """
        low, high = self._start_bounds()
        q = self.robot.neutral()
        for _ in range(max_tries):
            q[self.controlled] = rng.uniform(low, high)  # finite and in range by construction
            if self._start_ok(q):
                return q.copy()
        raise InvalidArgument(f"no legal start found in {max_tries} draws for {self.scene!r}")

    def sample_starts(
        self, rngs: Sequence[np.random.Generator], max_tries: int = 100_000
    ) -> FloatArray:
        """For each generator, the start :meth:`sample_start` would draw from it; shape (n, nq).

        Each generator's candidates are drawn :data:`START_BLOCK` at a time (the same values,
        in the same order, as one-at-a-time draws) and screened together with batched
        kinematics (:func:`~oscar_kit.targets.maybe_in_reach_space`, which never drops a
        candidate the exact test accepts); the first survivor passing :meth:`sample_start`'s
        exact tests is the start. So the starts equal :meth:`sample_start`'s bit for bit, but
        every generator is advanced by whole blocks: use fresh generators (as the protocol and
        the evolution runs do), not ones drawn from again afterwards.
        """
        low, high = self._start_bounds()
        return draw_starts(self.world, np.zeros(len(rngs), np.int64), rngs, low, high, max_tries)

    def _start_bounds(self) -> tuple[FloatArray, FloatArray]:
        low = self.robot.lower[self.controlled].copy()
        high = self.robot.upper[self.controlled].copy()
        low[0] = max(low[0], -START_JOINT1_RAD)
        high[0] = min(high[0], START_JOINT1_RAD)
        return low, high

    def _start_ok(self, q: FloatArray) -> bool:
        hand = self.robot.hand_position_trusted(q)
        if not in_reach_space(hand) or self.scene.obstacle_distance(hand) < OBSTACLE_MARGIN_M:
            return False
        return not self._full_checker().in_collision(q)

    def _full_checker(self) -> CollisionChecker:
        if self._full is None:
            self._full = CollisionChecker(self.robot, self.scene, mode="full_arm")
        return self._full


def replay_rule(controller: object, joint_limits: object = None) -> JointLimitRule:
    """The joint-limit rule to run ``controller`` under: ``joint_limits`` if given, else the
    rule it records (:func:`~oscar_kit.reach.rules.replay_rules`)."""
    rule = None if joint_limits is None else check_joint_limits(joint_limits)
    return replay_rules(controller, joint_limits=rule).joint_limits


def sample_starts_by_task(
    tasks: Sequence[ReachTask],
    rngs: Sequence[np.random.Generator],
    world: World | None = None,
) -> FloatArray:
    """Start ``i`` drawn by ``tasks[i]`` from ``rngs[i]``; shape (n, nq).

    Equal to ``[t.sample_start(r) for t, r in zip(tasks, rngs)]`` bit for bit (see
    :meth:`ReachTask.sample_starts`, which also says how the generators are advanced). With a
    ``world`` whose scenes include every task's scene (the same objects), all trials are drawn
    as one batch; else one batch per task.
    """
    if len(tasks) != len(rngs):
        raise InvalidArgument(f"one generator per task expected, got {len(rngs)} for {len(tasks)}")
    if not tasks:
        return np.zeros((0, 0))
    if world is not None:
        index = {id(sc): k for k, sc in enumerate(world.scenes)}
        same_robot = all(t.robot is world.robot for t in tasks)
        if same_robot and all(id(t.scene) in index for t in tasks):
            low, high = tasks[0]._start_bounds()
            scene = np.array([index[id(t.scene)] for t in tasks], dtype=np.int64)
            return draw_starts(world, scene, rngs, low, high)
    starts = np.zeros((len(tasks), tasks[0].robot.nq))
    groups: dict[int, list[int]] = {}
    for i, task in enumerate(tasks):
        groups.setdefault(id(task), []).append(i)
    for rows in groups.values():
        starts[rows] = tasks[rows[0]].sample_starts([rngs[i] for i in rows])
    return starts


__all__ = [
    "DEFAULT_JOINT_LIMITS",
    "JOINT_LIMIT_RULES",
    "MAX_MOVES",
    "OBSTACLE_MARGIN_M",
    "OUTCOMES",
    "START_BLOCK",
    "START_JOINT1_RAD",
    "SUBSTEP_M",
    "Episode",
    "JointLimitRule",
    "Outcome",
    "ReachRules",
    "ReachTask",
    "check_joint_limits",
    "replay_rule",
    "sample_starts_by_task",
]
