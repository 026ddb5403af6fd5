"""The move loop of the reach task, once, for a batch of trials in lock-step (design §5).

One trial: the arm starts in a legal, collision-free configuration and a controller moves the
controlled joints (at most the stage's step limit per joint per move) until one of

1. the controller stops the arm (``"stopped"``),
2. a move would leave the joint limits or put the arm below the floor (``"illegal"``),
3. a move would hit an obstacle, or in full-arm mode another link (``"collision"``),
4. ``max_moves`` moves have been made (``"max_moves"``).

A move that would be illegal or collide is not made: the last legal configuration is the final
one. Under the ``"saturate"`` joint-limit rule a joint that a move would take past its limit
stops at the limit instead (:func:`~oscar_kit.world.motion.apply_moves`).

:class:`Lockstep` runs that loop for B trials at once: each :meth:`Lockstep.step` makes one move
of every trial still running, with the world's batched kinematics, sensors and move rule
(:class:`~oscar_kit.world.model.World`). Every quantity is computed row by row, so a trial's
result does not depend on the other trials of its batch. The controllers are outside: a caller
reads :meth:`Lockstep.inputs` (what the running trials see) and passes the stops and joint
steps back. The batched back-end drives it with B networks at once; ``ReachTask.rollout`` and
the Gymnasium env drive a batch of one with any controller, and record the episode.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import Contact
from oscar_kit.controller import BIAS_INPUT, camera_offsets_m, capped_offsets_cm
from oscar_kit.errors import ControllerError, InvalidArgument, InvalidConfiguration
from oscar_kit.network import N_OUTPUTS
from oscar_kit.reach.episode import Episode
from oscar_kit.reach.results import BatchResult, trial_scores
from oscar_kit.reach.rules import (
    CODE_COLLISION,
    CODE_ILLEGAL,
    CODE_MAX_MOVES,
    CODE_STOPPED,
    OUTCOMES,
    ReachRules,
)
from oscar_kit.world.arrays import some
from oscar_kit.world.compiled import (
    KERNEL_CONFIRM,
    KERNEL_ILLEGAL,
    RUN_COLLISION,
    RUN_ILLEGAL,
    RUN_NONFINITE,
    RUN_STOPPED,
    ArmKernel,
    HandKernel,
    decide_inputs,
)
from oscar_kit.world.contacts import BodyPoses, check_scene_index, concat_poses
from oscar_kit.world.layout import (
    N_JOINT_INPUTS,
    PAPER_LAYOUT,
    NoiseStream,
    SensorLayout,
    TrialNoise,
    trial_noise_keys,
)
from oscar_kit.world.model import World
from oscar_kit.world.motion import ALLOWED, apply_moves

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class MoveInputs:
    """What the controllers of the running trials see before a move, one row per trial.

    Attributes:
        trial: Index of each row's trial in the batch, (m,).
        moves: Moves each row's trial has made so far, (m,).
        q: Configurations [rad], (m, nq).
        hand: Hand positions [m], (m, 3).
        target: Targets [m], (m, 3).
        camera_rotation: Camera frames (columns = camera axes), (m, 3, 3).
        offset_cm: Target − hand in the camera frame [cm], capped to ±10, (m, 3).
        sensors_cm: The layout's range sensors [cm], (m, sensors) (the paper's: the six
            hand sensors).
        joints_rad: The controlled joints' angles [rad], (m, 3), under a layout with
            ``joint_inputs``; else (m, 0).
        bias_input: Whether the networks also read the constant
            :data:`~oscar_kit.controller.BIAS_INPUT`, last (the layout's ``bias_input``).
    """

    trial: IntArray
    moves: IntArray
    q: FloatArray
    hand: FloatArray
    target: FloatArray
    camera_rotation: FloatArray
    offset_cm: FloatArray
    sensors_cm: FloatArray
    joints_rad: FloatArray
    bias_input: bool = False

    def __len__(self) -> int:
        return len(self.trial)

    @property
    def vector(self) -> FloatArray:
        """The network inputs per row: capped offset [cm], the sensors [cm], then the joint
        angles [rad] and the constant if the layout reads them (the paper's 9 inputs)."""
        bias = np.full((len(self), int(self.bias_input)), BIAS_INPUT)
        return np.concatenate([self.offset_cm, self.sensors_cm, self.joints_rad, bias], axis=1)


def check_starts(
    world: World,
    rules: ReachRules,
    q: FloatArray,
    scene: IntArray,
    trial: Sequence[int] | IntArray | None = None,
) -> None:
    """Raise :class:`InvalidConfiguration` for a start out of limits or in contact.

    ``trial`` numbers the rows in the messages (none for a single trial).
    """
    robot = world.robot
    kernel = world.kernel(rules.mode)
    # The compiled check of a zero move: starts it allows (within the limits, above the floor,
    # nothing within the broad-phase margin) pass the exact check below too.
    if kernel is not None and len(q) and kernel.starts_clear(q, scene):
        return
    mover = world.motion(rules.mode)
    legal = mover.within_limits(q)

    def prefix(i: int) -> str:
        return "" if trial is None else f"trial {int(trial[i])}: "

    if not legal.all():
        i = int(np.flatnonzero(~legal)[0])
        try:
            robot.check_within_limits(q[i])
        except InvalidConfiguration as exc:
            raise InvalidConfiguration(f"{prefix(i)}start {exc}") from None
    floor, touch = mover.contacts.contacts(q, scene)
    if (floor | touch).any():
        i = int(np.flatnonzero(floor | touch)[0])
        report = mover.contacts.checkers[int(scene[i])].check(q[i])
        touching = ", ".join(f"{c.body}-{c.other}" for c in report.contacts)
        raise InvalidConfiguration(
            f"{prefix(i)}start configuration is not collision-free ({touching})"
        )


class Lockstep:
    """B trials of the reach task advancing one move at a time.

    Args:
        world: The arm and the scenes.
        rules: The trial rules.
        start_q: Start configurations [rad], (B, nq): legal and collision-free.
        target: Targets [m], (B, 3).
        scene: Scene index of each trial, (B,).
        record: Keep every configuration and hand position, for :meth:`episodes`.
        trial_ids: Numbers of the trials in error messages (``None``: the row numbers; a
            batch of one without them names no trial).
        noise: The sensor noise the trials continue (a secondary stage's,
            :class:`~oscar_kit.world.layout.NoiseStream`; ``None``: each trial's own).

    Raises:
        InvalidArgument: Malformed arrays or scene indices.
        InvalidConfiguration: A start is out of limits or in contact.
    """

    def __init__(
        self,
        world: World,
        rules: ReachRules,
        start_q: FloatArray,
        target: FloatArray,
        scene: IntArray,
        *,
        record: bool = False,
        trial_ids: Sequence[int] | None = None,
        noise: NoiseStream | None = None,
    ) -> None:
        self.world = world
        self.rules = rules
        q0 = world.kinematics.validate(start_q)
        n = len(q0)
        target = np.asarray(target, dtype=np.float64)
        if target.shape != (n, 3):
            raise InvalidArgument(f"target must have shape ({n}, 3) [m], got {target.shape}")
        sc = check_scene_index(scene, len(world.scenes))
        if sc.shape != (n,):
            raise InvalidArgument(f"scene must have shape ({n},), got {sc.shape}")
        #: Number of each trial in error messages.
        self.trial_ids = np.arange(n) if trial_ids is None else np.asarray(trial_ids, np.int64)
        check_starts(world, rules, q0, sc, None if trial_ids is None and n == 1 else self.trial_ids)
        self.contacts = world.contacts(rules.mode)
        self.mover = world.motion(rules.mode)
        self._full_arm = rules.mode == "full_arm"
        self._hand_body = self.contacts.hand_body()
        self._ctrl = self.mover.controlled
        robot = world.robot
        self._lower, self._upper = robot.lower[self._ctrl], robot.upper[self._ctrl]
        # Own copies: restart writes into them, and the caller's may be read-only.
        self.start_q, self.target, self.scene = q0.copy(), target.copy(), sc.copy()
        self.outcome = np.full(n, CODE_MAX_MOVES, dtype=np.int64)
        self.moves = np.zeros(n, dtype=np.int64)
        self.final_q = q0.copy()
        # The state of the trials still running, compacted as trials finish.
        self._idx = np.arange(n)
        self._q = q0.copy()
        #: The sensors the controllers read.
        self.layout = rules.sensors
        #: The layout the controllers read when it is a longer one's readings capped under
        #: noise (``read_range_m``: a secondary behind a longer-range primary); ``layout`` is
        #: then the longer one, which is read, noise and all, and capped (:meth:`_observe`).
        self._capped: SensorLayout | None = None
        if self.layout.read_range_m is not None and self.layout.noisy:
            self._capped, self.layout = self.layout, self.layout.read_longer()
        if self.layout.joint_inputs and len(self._ctrl) != N_JOINT_INPUTS:
            raise InvalidArgument(
                f"sensor layout {self.layout.name!r} reads {N_JOINT_INPUTS} joint angles, but "
                f"the robot controls {len(self._ctrl)} joints: use a layout without joint_inputs"
            )
        #: Each trial's sensor noise for all its observations, drawn now (None: noise-free).
        if noise is not None and len(noise) != n:
            raise InvalidArgument(f"{n} trials, but the noise stream of {len(noise)}")
        self._noise = self._draw_noise(q0 if noise is None else noise.start_q, target, sc, noise)
        #: The compiled move where it applies, else ``None``: numpy. Hand mode: with the
        #: paper's six hand sensors in either reading, along world axes or the hand's frame
        #: (which it reads too, :meth:`HandKernel.reads`), noisy or not; full arm: with any
        #: sensors (the paper's noise-free world-axis ones read by the kernel). Other layouts
        #: are read by the world's compiled ``layout_reader`` where it applies, in either
        #: mode; noise added by numpy (and by the fused hand-mode loop).
        self.kernel: HandKernel | ArmKernel | None = None
        if self._full_arm:
            self.kernel = world.kernel(rules.mode)
        elif self.layout.without_noise().hand_six_frame is not None:
            hand_kernel = world.kernel(rules.mode)
            if isinstance(hand_kernel, HandKernel) and hand_kernel.reads(
                self.layout.without_noise()
            ):
                self.kernel = hand_kernel
        #: Whether the kernel reads the sensors: the hand kernel always, the full-arm one the
        #: paper's world-axis sensors (in the hand's frame if ``_body_frame``: hand mode).
        self._kernel_reads = self.kernel is not None and (
            self.layout.paper_geometry or not self._full_arm
        )
        self._body_frame = self.layout.without_noise().hand_six_frame == "body"
        self._hand, self._camera, self._poses = self._poses_of(self._q)
        self.start_hand = self._hand.copy()
        self._pairs = self._pairs_of(self._q, self._poses)
        self.record = record
        self._path_q: list[list[FloatArray]] = [[q0[i].copy()] for i in range(n)] if record else []
        self._path_hand: list[list[FloatArray]] = (
            [[self._hand[i].copy()] for i in range(n)] if record else []
        )
        self.blocked_q: list[FloatArray | None] = [None] * n

    @property
    def running(self) -> bool:
        """Whether any trial is still running."""
        return bool(len(self._idx))

    @property
    def running_trials(self) -> IntArray:
        """The trials still running, in increasing order."""
        return self._idx.copy()

    def configurations(self) -> FloatArray:
        """Every trial's configuration now [rad], (B, nq): the current one of a running trial,
        the final one of a trial that has ended."""
        q = self.final_q.copy()
        q[self._idx] = self._q
        return q

    def inputs(self) -> MoveInputs:
        """What the running trials see before their next move."""
        return self._observe(self._idx, self._q, self._hand, self._camera)

    def inputs_of(self, trials: npt.ArrayLike) -> MoveInputs:
        """What trials ``trials`` see at their configurations now (running or ended: an ended
        trial is seen at its final configuration)."""
        idx = np.asarray(trials, dtype=np.int64).reshape(-1)
        q = self.configurations()[idx]
        hand, camera, _ = self._poses_of(q)
        return self._observe(idx, q, hand, camera)

    def _pairs_of(self, q: FloatArray, poses: BodyPoses | None) -> IntArray | None:
        """The self pairs trials starting at ``q`` need checked (full arm; ``poses`` those of
        ``q`` if known), else ``None``."""
        if not self._full_arm:
            return None
        return self.mover.pairs_to_check(self.contacts.body_poses(q) if poses is None else poses)

    def _poses_of(self, q: FloatArray) -> tuple[FloatArray, FloatArray | None, BodyPoses | None]:
        """Hand positions, camera frames and (numpy path) body poses of configurations ``q``."""
        if self.kernel is not None:
            hand, camera = self.kernel.poses(q)
            return hand, camera, None
        poses = self.contacts.body_poses(q, camera=True)
        return poses.translation[:, self._hand_body], poses.camera_rotation, poses

    def _observe(
        self, idx: IntArray, q: FloatArray, hand: FloatArray, camera: FloatArray | None
    ) -> MoveInputs:
        if camera is None:  # body_poses(camera=True) always has it
            raise InvalidArgument("camera rotations are needed for the target offset")
        target = self.target[idx]
        if self.kernel is not None and self._kernel_reads:
            offset_cm, distance_cm = self.kernel.observe(
                hand,
                camera,
                target,
                self.scene[idx],
                self._body_frame,
                self.layout.range_cm,
                self.layout.offset_cap == "direction",
                self.layout.offset_cap_cm,
            )
            if self._noise is not None:
                distance_cm = self._noise.apply(self.layout, distance_cm, idx, self.moves[idx])
            sensors_cm = self.layout.encode(distance_cm)
        else:
            offset_cm = capped_offsets_cm(
                camera_offsets_m(target - hand, camera),
                self.layout.offset_cap,
                self.layout.offset_cap_cm,
            )
            sensors_cm = self._sensors_cm(idx, q, hand)
        if self._capped is not None:
            sensors_cm = self._capped.cap_readings(sensors_cm, self.layout)
        return MoveInputs(
            trial=idx,
            moves=self.moves[idx],
            q=q,
            hand=hand,
            target=target,
            camera_rotation=camera,
            offset_cm=offset_cm,
            sensors_cm=sensors_cm,
            joints_rad=q[:, self._ctrl] if self.layout.joint_inputs else np.empty((len(q), 0)),
            bias_input=self.layout.bias_input,
        )

    def _sensors_cm(self, idx: IntArray, q: FloatArray, hand: FloatArray) -> FloatArray:
        """The layout's readings of rows ``idx`` (compiled in either mode where the full-arm
        kernel applies, :meth:`World.layout_reader <oscar_kit.world.model.World.layout_reader>`;
        else numpy; the paper's six hand sensors with the compiled hand-mode move are read by
        :meth:`_observe`), with its noise if any: the
        noise of a trial's observations is drawn from its own stream when it starts
        (:meth:`_draw_noise`), so reading one twice gives the same values; then the
        layout's reading rule (:meth:`SensorLayout.encode
        <oscar_kit.world.layout.SensorLayout.encode>`)."""
        layout, scene = self.layout, self.scene[idx]
        reader = self.world.layout_reader(layout)
        if reader is not None:  # compiled, equal to LayoutSensors bit for bit
            clean = reader.read_cm(q, scene)
        elif layout.without_noise().range_sensors() == PAPER_LAYOUT:
            clean = self.world.sensors.read_cm(hand, scene)
        else:
            poses = self.world.contacts("full_arm").body_poses(q)
            clean = self.world.layout_sensors(layout).read_cm(
                poses.rotation, poses.translation, poses.half_axis, scene
            )
        if self._noise is None:
            return layout.encode(clean)
        return layout.encode(self._noise.apply(layout, clean, idx, self.moves[idx]))

    def _draw_noise(
        self,
        q0: FloatArray,
        target: FloatArray,
        sc: IntArray,
        stream: NoiseStream | None = None,
    ) -> TrialNoise | None:
        """The sensor noise of trials starting at ``q0`` (``None`` if the layout has none):
        every observation a trial can read, after 0 to ``max_moves`` moves, from the trial's
        own stream (:meth:`TrialNoise.draw <oscar_kit.world.layout.TrialNoise.draw>`), or
        from the part of a longer trial's stream that ``stream`` says they continue (then
        ``q0`` is that trial's start)."""
        if not self.layout.noisy:
            return None
        scenes = [self.world.scenes[int(s)].digest() for s in sc]
        keys = trial_noise_keys(self.layout, q0, target, scenes)
        return TrialNoise.draw(self.layout, keys, self.rules.max_moves + 1, stream)

    def step(self, stop: npt.ArrayLike, dq: npt.ArrayLike) -> None:
        """One move of every running trial: stop it, or step its controlled joints by ``dq``.

        Args:
            stop: Per running trial (the rows of :meth:`inputs`), whether to stop, (m,).
            dq: Joint steps [rad], (m, controlled); rows that stop are ignored.
        """
        if not self.running:
            raise InvalidArgument("no trial is running: every trial of the batch has ended")
        idx, q = self._idx, self._q
        stop_arr = np.asarray(stop, dtype=bool).reshape(-1)
        dq_arr = np.asarray(dq, dtype=np.float64)
        if stop_arr.shape != (len(idx),) or dq_arr.shape != (len(idx), len(self._ctrl)):
            raise InvalidArgument(
                f"step needs {len(idx)} stops and ({len(idx)}, {len(self._ctrl)}) steps, one "
                f"per running trial; got {stop_arr.shape} and {dq_arr.shape}"
            )
        go = ~stop_arr
        self.outcome[idx[~go]] = CODE_STOPPED
        self.final_q[idx[~go]] = q[~go]
        go_rows = np.flatnonzero(go)
        q_from = q[go]
        sc = self.scene[idx[go]]
        poses_to: BodyPoses | None = None
        if isinstance(self.kernel, ArmKernel):
            q_to, hand_to, camera_to, code = self.kernel.move(
                q_from, dq_arr[go], sc, self.rules.saturate, self._pairs
            )
        elif self.kernel is not None:
            q_to, hand_to, camera_to, code = self._kernel_move(q_from, dq_arr[go], sc)
        else:
            q_to = apply_moves(
                q_from, dq_arr[go], self._ctrl, self._lower, self._upper, self.rules.joint_limits
            )
            poses_from = None
            if self._full_arm and self._poses is not None:
                poses_from = self._poses.take(go_rows)
            poses_to = self.contacts.body_poses(q_to, camera=True)
            code = self.mover.check(q_from, q_to, poses_from, poses_to, sc, self._pairs)
        run_idx = idx[go]
        refused = code != ALLOWED
        self.outcome[run_idx[refused]] = code[refused]
        self.final_q[run_idx[refused]] = q_from[refused]
        if self.record and some(refused):
            for r in np.flatnonzero(refused):
                self.blocked_q[int(run_idx[r])] = self.mover.refused_configuration(
                    q_from[r], q_to[r], int(sc[r])
                )
        ok = np.flatnonzero(~refused)
        self._idx = run_idx[ok]
        self.moves[self._idx] += 1
        self._q = q_to[ok]
        if poses_to is not None:
            self._poses = poses_to.take(ok)
            self._hand = self._poses.translation[:, self._hand_body]
            self._camera = self._poses.camera_rotation
        else:
            self._hand, self._camera = hand_to[ok], camera_to[ok]
        if self.record:
            for row, i in enumerate(self._idx.tolist()):
                self._path_q[i].append(self._q[row].copy())
                self._path_hand[i].append(self._hand[row].copy())
        # Trials that have made all their moves end here ("max_moves").
        spent = self.moves[self._idx] >= self.rules.max_moves
        if some(spent):
            done = self._idx[spent]
            self.outcome[done] = CODE_MAX_MOVES
            self.final_q[done] = self._q[spent]
            self._keep(np.flatnonzero(~spent))

    def _keep(self, rows: IntArray) -> None:
        """Keep only running rows ``rows`` (positions in the running state)."""
        self._idx, self._q = self._idx[rows], self._q[rows]
        self._hand = self._hand[rows]
        if self._camera is not None:
            self._camera = self._camera[rows]
        if self._poses is not None:
            self._poses = self._poses.take(rows)

    def restart(
        self,
        trials: npt.ArrayLike,
        start_q: FloatArray,
        target: FloatArray,
        scene: npt.ArrayLike,
    ) -> None:
        """Start new trials in the slots ``trials`` of trials that have ended (an env's reset).

        Raises:
            InvalidArgument: A slot's trial is still running, or the arrays do not match.
            InvalidConfiguration: A start is out of limits or in contact.
        """
        idx = np.asarray(trials, dtype=np.int64).reshape(-1)
        q0 = self.world.kinematics.validate(start_q)
        t = np.asarray(target, dtype=np.float64)
        sc = check_scene_index(scene, len(self.world.scenes))
        if q0.shape[0] != len(idx) or t.shape != (len(idx), 3) or sc.shape != (len(idx),):
            raise InvalidArgument("restart needs one start, target and scene per slot")
        if np.isin(idx, self._idx).any():
            raise InvalidArgument("restart: a slot's trial is still running")
        check_starts(self.world, self.rules, q0, sc, self.trial_ids[idx])
        self.start_q[idx], self.target[idx], self.scene[idx] = q0, t, sc
        fresh = self._draw_noise(q0, t, sc)
        if self._noise is not None and fresh is not None:
            self._noise.renew(idx, fresh)
        self.outcome[idx] = CODE_MAX_MOVES
        self.moves[idx] = 0
        self.final_q[idx] = q0
        for i in idx.tolist():
            self.blocked_q[i] = None
        hand, camera, poses = self._poses_of(q0)
        self.start_hand[idx] = hand
        if self.record:
            for row, i in enumerate(idx.tolist()):
                self._path_q[i] = [q0[row].copy()]
                self._path_hand[i] = [hand[row].copy()]
        extra = self._pairs_of(q0, poses)
        if extra is not None:
            base = np.arange(0) if self._pairs is None else self._pairs
            self._pairs = np.union1d(base, extra).astype(np.int64)
        order = np.argsort(np.concatenate([self._idx, idx]), kind="stable")
        self._idx = np.concatenate([self._idx, idx])[order]
        self._q = np.concatenate([self._q, q0])[order]
        self._hand = np.concatenate([self._hand, hand])[order]
        if self._camera is not None and camera is not None:
            self._camera = np.concatenate([self._camera, camera])[order]
        if self._poses is not None and poses is not None:
            self._poses = concat_poses(self._poses, poses).take(order)

    def _kernel_move(
        self, q_from: FloatArray, dq: FloatArray, scene: IntArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, IntArray]:
        """The compiled hand-mode move; the boxes it flags are settled by python-fcl, as in
        numpy."""
        kernel = self.kernel
        if not isinstance(kernel, HandKernel):  # only called with the hand kernel
            raise InvalidArgument("no compiled move for this world")
        q_to, hand, camera, kcode, flags = kernel.move(q_from, dq, scene, self.rules.saturate)
        code = np.where(kcode == KERNEL_ILLEGAL, CODE_ILLEGAL, ALLOWED).astype(np.int64)
        confirm = np.flatnonzero(kcode == KERNEL_CONFIRM)
        if len(confirm):
            poses = self.contacts.body_poses(q_to[confirm])
            for row, i in enumerate(confirm.tolist()):
                for box in np.flatnonzero(flags[i]).tolist():
                    if self.contacts.confirm_obstacle(poses, row, 0, box, int(scene[i])):
                        code[i] = CODE_COLLISION
                        break
        return q_to, hand, camera, code

    def finish_with_networks(self, w_in: FloatArray, w_out: FloatArray) -> bool:
        """Run every running trial to its end with network *i* on trial *i*, the networks
        compiled: in hand mode each whole trial in one compiled loop
        (:meth:`~oscar_kit.world.compiled.HandKernel.run_networks`); in full-arm mode the
        lock-step loop with each step's sensors (the paper's; other layouts read by numpy),
        forward passes and action rule in one compiled call
        (:meth:`~oscar_kit.world.compiled.ArmKernel.decide`) and the compiled full-arm move.

        Returns ``False`` (and changes nothing) where that does not apply: no compiled move,
        a recorded batch, readings capped from a longer range (hand mode), or networks that
        are not 9-16-7 (hand mode) or of the layout's inputs, 16 hidden units and 7 outputs
        (full arm). The result equals driving
        :meth:`step` with :func:`oscar_kit.network.forward` up to the rounding of the forward
        pass (see :mod:`oscar_kit.rollout.batched`).

        Raises:
            ControllerError: A network's outputs are not finite.
        """
        kernel = self.kernel
        n = len(self.start_q)
        if isinstance(kernel, ArmKernel) and not self.record:
            return self._finish_in_lockstep(kernel, w_in, w_out)
        if not isinstance(kernel, HandKernel) or self.record or self._camera is None:
            return False
        if self._capped is not None:  # the compiled loop reads at one range
            return False
        if w_in.ndim != 3 or w_in.shape[0] != n or w_in.shape[2] != self.layout.n_inputs:
            return False
        if w_out.shape != (n, N_OUTPUTS, w_in.shape[1]):
            return False
        idx = self._idx
        q = np.array(self._q, dtype=np.float64, order="C")
        hand = np.array(self._hand, dtype=np.float64, order="C")
        camera = np.array(self._camera, dtype=np.float64, order="C")
        moves = self.moves[idx].copy()
        scene = self.scene[idx]
        status, outputs = kernel.run_networks(
            q,
            hand,
            camera,
            moves,
            self.target[idx],
            scene,
            w_in[idx],
            w_out[idx],
            self.rules.step_limit_rad,
            self.rules.max_moves,
            self.rules.saturate,
            self.layout.reading == "proximity",
            self._body_frame,
            self.layout.range_cm,
            self.layout.joint_inputs,
            self.layout.offset_cap == "direction",
            None if self._noise is None else self._noise.rows(idx),
            self.layout.bias_input,
            self.layout.offset_cap_cm,
            self.rules.full_step_at,
        )
        bad = np.flatnonzero(status == RUN_NONFINITE)
        if len(bad):  # the first to fail in the step loop: fewest moves, then lowest trial
            first = int(bad[np.lexsort((idx[bad], moves[bad]))[0]])
            raise ControllerError(
                f"trial {int(self.trial_ids[idx[first]])}: network outputs must be finite, "
                f"got {outputs[first].tolist()}",
                outputs[first],
            )
        codes = np.full(len(idx), CODE_MAX_MOVES, dtype=np.int64)
        codes[status == RUN_STOPPED] = CODE_STOPPED
        codes[status == RUN_ILLEGAL] = CODE_ILLEGAL
        codes[status == RUN_COLLISION] = CODE_COLLISION
        self.outcome[idx] = codes
        self.moves[idx] = moves
        self.final_q[idx] = q
        self._keep(np.arange(0))
        return True

    def _finish_in_lockstep(self, kernel: ArmKernel, w_in: FloatArray, w_out: FloatArray) -> bool:
        """:meth:`finish_with_networks` in full-arm mode: one compiled decision of every running
        trial per step, then :meth:`step` (the compiled full-arm move and python-fcl)."""
        n = len(self.start_q)
        if w_in.ndim != 3 or w_in.shape[0] != n or w_in.shape[2] != self.layout.n_inputs:
            return False
        if w_out.shape != (n, N_OUTPUTS, w_in.shape[1]) or len(self._ctrl) != 3:
            return False
        w1 = np.require(w_in, dtype=np.float64, requirements=["C", "W"])
        w2 = np.require(w_out, dtype=np.float64, requirements=["C", "W"])
        target = np.require(self.target, dtype=np.float64, requirements=["C", "W"])
        scene = np.require(self.scene, dtype=np.int64, requirements=["C", "W"])
        step_rad, full = self.rules.step_limit_rad, self.rules.full_step_at
        paper = self.layout.is_paper
        while self.running:
            idx = self._idx
            if paper and self._camera is not None:
                status, outputs, dq = kernel.decide(
                    idx, self._hand, self._camera, target, scene, w1, w2, step_rad, full
                )
            else:
                seen = self._observe(idx, self._q, self._hand, self._camera)
                status, outputs, dq = decide_inputs(idx, seen.vector, w1, w2, step_rad, full)
            bad = np.flatnonzero(status == RUN_NONFINITE)
            if len(bad):  # as the step loop: the first running row
                first = int(bad[0])
                raise ControllerError(
                    f"trial {int(self.trial_ids[idx[first]])}: network outputs must be "
                    f"finite, got {outputs[first].tolist()}",
                    outputs[first],
                )
            self.step(status == RUN_STOPPED, dq)
        return True

    def result(self) -> BatchResult:
        """The end of every trial (trials still running end as ``"max_moves"``)."""
        final_q = self.configurations()
        hand_end = self.world.kinematics.hand_position(final_q)
        score, d0, d1 = trial_scores(self.start_hand, hand_end, self.target)
        return BatchResult(self.outcome.copy(), score, d1 * 100.0, d0 * 100.0, self.moves, final_q)

    def episodes(self) -> list[Episode]:
        """The recorded episode of every trial (needs ``record=True``)."""
        if not self.record:
            raise InvalidArgument("episodes need a Lockstep made with record=True")
        result = self.result()
        out = []
        for i in range(len(self.start_q)):
            outcome = OUTCOMES[int(result.outcome[i])]
            blocked = self.blocked_q[i]
            contacts: tuple[Contact, ...] = ()
            if blocked is not None and self.world.robot.within_limits(blocked):
                contacts = self.contacts.checkers[int(self.scene[i])].check(blocked).contacts
            out.append(
                Episode(
                    q=np.array(self._path_q[i]),
                    hand=np.array(self._path_hand[i]),
                    target=self.target[i].copy(),
                    outcome=outcome,
                    score=float(result.score[i]),
                    start_distance_cm=float(result.start_distance_cm[i]),
                    final_distance_cm=float(result.final_distance_cm[i]),
                    mode=self.rules.mode,
                    placement=self.world.scenes[int(self.scene[i])].placement,
                    blocked_q=blocked,
                    contacts=contacts,
                    robot_name=self.world.robot.name,
                    step_limit_deg=self.rules.step_limit_deg,
                    joint_limits=self.rules.joint_limits,
                    max_moves=self.rules.max_moves,
                    sensors=self.rules.sensors,
                    full_step_at=self.rules.full_step_at,
                )
            )
        return out


__all__ = ["Lockstep", "MoveInputs", "check_starts"]
