"""The controller interface of the reach task: an observation in, joint steps and stop out.

A controller is any object with ``act(observation) -> Action`` (and optionally ``reset()``,
called at the start of every trial, and ``begin(task, start_q, target)``, called after it with
the :class:`~oscar_kit.task.ReachTask` of the trial, for controllers that need the scene, such
as a motion planner). The observation carries everything a controller may use:
the paper's 9 inputs (:attr:`Observation.vector`, target − hand in cm capped to ±10 cm, then
the six proximity sensors in cm) and, for model-based controllers such as the DLS baseline, the
joint configuration and the hand and target positions in SI units.

The target offset is expressed in the **end-effector camera frame**: the paper's input is
"camera-based" and its camera sits in the end effector (paper §4; ``docs/design.md`` §4). The
choice matters: a single fixed linear map from camera-frame offset to joint steps moves the
hand toward the target in 99.6% of (configuration, direction) pairs of the reach space and is a
descent direction for every error in 83% of configurations, against 17% for world-axis offsets
(``docs/evolution_findings.md``). The proximity sensors stay on world axes (design §3).

Networks read only :attr:`Observation.vector`; the DLS baseline reads only ``q`` and the
positions (it never looks at the sensors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Literal, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import ControllerError, InvalidArgument, as_float_array

if TYPE_CHECKING:
    from oscar_kit.world.layout import SensorLayout

FloatArray = npt.NDArray[np.float64]

#: The visual input cap of the paper (§4.2) [cm].
TARGET_CAP_CM = 10.0
#: The constant a sensor layout with ``bias_input`` feeds the networks' last input: a clear
#: sensor's reading under the paper's 10 cm range, so SANE's weight scale treats it as it
#: treats the other inputs.
BIAS_INPUT = 10.0
#: How the target offset is capped: ``"components"``, the paper's (each component to ±10 cm on
#: its own, so a far target reads ±10 in every component beyond the cap), or ``"direction"``
#: (the offset scaled as a whole until its largest component is ±10 cm: it keeps the
#: direction; *beyond the paper*, ``docs/recipes.md``).
OffsetCap = Literal["components", "direction"]
OFFSET_CAPS: tuple[OffsetCap, ...] = ("components", "direction")
#: Size of the network input: 3 capped target offsets + 6 sensors.
N_INPUTS = 9
#: Step limits of the two stages [deg].
#: Activations within this of a decision threshold (a direction unit's 0, the override's 0)
#: count as undecided: the joint does not turn, the arm is not stopped. A linear unit fed only
#: by saturated hidden units sums to a few 1e-16 whose sign is the rounding of its floating-point
#: implementation (numpy's tanh and a compiled logistic differ in the last bit), so without a
#: dead band the same network would take other moves on other back-ends. Real activations are
#: of order 1; 1e-9 is far above any rounding of them and far below any decision they make.
DEAD_BAND = 1e-9

PRIMARY_STEP_DEG = 5.0
SECONDARY_STEP_DEG = 1.0


def camera_offsets_m(offset_world_m: FloatArray, camera_rotation: FloatArray) -> FloatArray:
    """Offsets (n, 3) [m] given in the world, expressed in camera frames (n, 3, 3) (columns =
    camera axes): ``offset @ rotation`` per row.

    Each rotation is read as a column-major block (Pinocchio's layout), so every row sums its
    products in the same order whatever the layout of the stack.
    """
    r = np.asarray(camera_rotation, dtype=np.float64)
    column_major = np.swapaxes(np.ascontiguousarray(np.swapaxes(r, -1, -2)), -1, -2)
    return np.matmul(np.asarray(offset_world_m)[:, None, :], column_major)[:, 0, :]


def capped_offsets_cm(
    offset_m: FloatArray, cap: OffsetCap = "components", cap_cm: float = TARGET_CAP_CM
) -> FloatArray:
    """Offsets (..., 3) [m] as the visual input [cm]: each component capped to ±``cap_cm``
    (the paper's 10 cm), or under ``cap="direction"`` each offset scaled until its largest
    component is ±``cap_cm``, where it is longer (:data:`OffsetCap`)."""
    v = np.asarray(offset_m, dtype=np.float64) * 100.0
    if cap == "components":
        return np.clip(v, -cap_cm, cap_cm)
    if cap != "direction":
        raise InvalidArgument(f"cap must be one of {list(OFFSET_CAPS)}, got {cap!r}")
    big = np.max(np.abs(v), axis=-1, keepdims=True)
    scale = cap_cm / np.where(big > cap_cm, big, cap_cm)
    return np.where(big > cap_cm, v * scale, v)


@dataclass(frozen=True, eq=False)
class Observation:
    """What a controller sees before one move.

    Attributes:
        q: Full joint configuration [rad], shape (nq,), read-only.
        hand: Hand position in the world frame [m], shape (3,).
        target: Target position in the world frame [m], shape (3,).
        sensors_cm: The proximity sensors [cm]: the paper's six on the hand (world −x, +x,
            −y, +y, +z, −z), or those of the task's sensor layout.
        move: Number of moves made so far in this trial.
        camera_rotation: Orientation of the end-effector camera frame in the world (3x3,
            columns = camera axes); the identity gives world-axis offsets.
        joints_rad: The controlled joints' angles [rad] when the task's sensor layout has
            ``joint_inputs`` (network inputs 10-12), else empty.
        offset_cap: How :attr:`offset_cm` is capped (the task's sensor layout's
            ``offset_cap``; :data:`OffsetCap`).
        bias_input: Whether the networks also read the constant :data:`BIAS_INPUT`, last (the
            task's sensor layout's ``bias_input``).
        offset_cap_cm: The cap of :attr:`offset_cm` [cm] (the task's sensor layout's
            ``offset_cap_cm``; the paper's 10 cm).
    """

    q: FloatArray
    hand: FloatArray
    target: FloatArray
    sensors_cm: FloatArray
    move: int
    camera_rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    joints_rad: FloatArray = field(default_factory=lambda: np.empty(0))
    offset_cap: OffsetCap = "components"
    bias_input: bool = False
    offset_cap_cm: float = TARGET_CAP_CM

    @property
    def offset_camera_m(self) -> FloatArray:
        """Target − hand in the camera frame [m], uncapped."""
        return camera_offsets_m((self.target - self.hand)[None, :], self.camera_rotation[None])[0]

    @property
    def offset_cm(self) -> FloatArray:
        """Target − hand in the camera frame [cm], each component capped to ±10 cm (the
        paper's visual input; ±``offset_cap_cm``), or scaled as a whole under
        ``offset_cap="direction"``."""
        return capped_offsets_cm(self.offset_camera_m, self.offset_cap, self.offset_cap_cm)

    @property
    def vector(self) -> FloatArray:
        """The network inputs: capped offset [cm], the sensors [cm], then the joint angles
        [rad] and the constant if the layout reads them (9 for the paper)."""
        bias = [BIAS_INPUT] if self.bias_input else []
        return np.concatenate([self.offset_cm, self.sensors_cm, self.joints_rad, bias])

    @property
    def distance_m(self) -> float:
        """Hand-to-target distance [m]."""
        return float(np.linalg.norm(self.target - self.hand))


@dataclass(frozen=True, eq=False)
class Action:
    """One move: steps of the controlled joints [rad] or a stop.

    Attributes:
        dq: Steps of the controlled joints [rad], shape (n_controlled,). Ignored when stopping.
        stop: End the trial without moving (the network's override unit).
    """

    dq: FloatArray
    stop: bool = False

    @classmethod
    def halt(cls, n_controlled: int = 3) -> Action:
        """The stop action."""
        return cls(np.zeros(n_controlled), stop=True)


@runtime_checkable
class Controller(Protocol):
    """Anything that maps an :class:`Observation` to an :class:`Action`."""

    def act(self, observation: Observation) -> Action:
        """Choose the next move."""
        ...


def check_handover_gate(within_cm: float | None) -> float:
    """A two-stage hand-over gate [cm] as a float (``None``: no gate, ``inf``).

    Raises:
        InvalidArgument: Not a number > 0 (or ``None``).
    """
    if within_cm is None:
        return math.inf
    if (
        isinstance(within_cm, bool)
        or not isinstance(within_cm, int | float)
        or not within_cm > 0.0  # NaN too
    ):
        raise InvalidArgument(
            f"handover_within_cm must be a number > 0 [cm] or None (no gate), got {within_cm!r}"
        )
    return float(within_cm)


class TwoStageController:
    """The paper's primary-then-secondary control (§4.1): the primary moves the arm until it
    stops or has made ``max_primary_moves`` moves, then the secondary takes over from there
    for at most ``max_secondary_moves`` moves.

    Run it in a task whose step limit admits the larger (primary) step and whose ``max_moves``
    is at least the sum of both budgets. :attr:`switch_move` is the move at which the secondary
    took over in the last trial (``None`` if it never did).

    Both stages read one sensor layout, the primary's, or the secondary reads the primary's
    sensors at a shorter range (:meth:`~oscar_kit.world.layout.SensorLayout.shortens`; e.g. a
    10 cm secondary behind a 20 cm primary): its readings are then the primary's capped.

    ``handover_within_cm`` (*beyond the paper*, whose secondary takes over wherever the primary
    stopped) gates the hand-over: where the primary ends that far or farther from the target,
    the secondary does not take over and the arm stays where the primary left it. ``None``:
    no gate.
    """

    name = "primary+secondary"

    def __init__(
        self,
        primary: Controller,
        secondary: Controller,
        max_primary_moves: int = 40,
        max_secondary_moves: int = 40,
        handover_within_cm: float | None = None,
    ) -> None:
        from oscar_kit.reach.rules import ReachRules, same_sensors

        self.handover_within_cm = handover_within_cm
        self._gate_m = check_handover_gate(handover_within_cm) / 100.0

        rules = [getattr(stage, "rules", None) for stage in (primary, secondary)]
        #: The secondary's layout and the primary's when the secondary reads the primary's
        #: sensors at a shorter range (its readings are then the primary's capped), else None.
        self._nearer: tuple[SensorLayout, SensorLayout] | None = None
        if all(isinstance(r, ReachRules) for r in rules):
            first, second = rules[0].sensors, rules[1].sensors  # type: ignore[union-attr]
            if second.shortens(first):
                self._nearer = (second, first)
            elif not same_sensors(first, second):
                raise InvalidArgument(
                    f"the primary reads sensor layout {first.name!r} and the secondary "
                    f"{second.name!r}: a two-stage controller reads one layout, or the "
                    "secondary reads the primary's at a shorter range (evolve the secondary "
                    "with the primary's sensors)"
                )
        #: The primary's recorded rules (evolved networks have them), else ``None``: the
        #: controller is replayed under them, so both stages read the sensors they were
        #: evolved with (:func:`~oscar_kit.reach.rules.replay_rules`).
        self.rules = rules[0] if isinstance(rules[0], ReachRules) else None
        self.primary = primary
        self.secondary = secondary
        self.max_primary_moves = max_primary_moves
        self.max_secondary_moves = max_secondary_moves
        self.step_limit_deg = float(getattr(primary, "step_limit_deg", PRIMARY_STEP_DEG))
        #: The joint-limit rule the primary records (evolved networks do), else ``None``.
        self.joint_limits: str | None = getattr(primary, "joint_limits", None)
        self.switch_move: int | None = None
        self._gated = False

    def reset(self) -> None:
        """Start a trial in the primary stage."""
        self.switch_move = None
        self._gated = False
        for stage in (self.primary, self.secondary):
            reset = getattr(stage, "reset", None)
            if callable(reset):
                reset()

    def act(self, observation: Observation) -> Action:
        """Primary until it stops or runs out of moves, then secondary."""
        if self._gated:
            return Action.halt(3)
        if self.switch_move is None:
            if observation.move < self.max_primary_moves:
                action = self.primary.act(observation)
                if not action.stop:
                    return action
            away = float(np.linalg.norm(np.asarray(observation.hand) - observation.target))
            if not away < self._gate_m:
                self._gated = True  # the gate keeps the secondary out: the trial ends here
                return Action.halt(3)
            self.switch_move = observation.move
        if observation.move - self.switch_move >= self.max_secondary_moves:
            return Action.halt(3)
        if self._nearer is not None:
            nearer, longer = self._nearer
            observation = replace(
                observation, sensors_cm=nearer.cap_readings(observation.sensors_cm, longer)
            )
        return self.secondary.act(observation)


def decode_action(
    outputs: npt.ArrayLike, step_limit_rad: float, full_step_at: float = 1.0
) -> Action:
    """The :class:`Action` of a 7-vector of output activations in design §4 order.

    ``[dir1, mag1, dir2, mag2, dir3, mag3, override]``: joint *i* moves by
    ``sign(dir_i) * min(1, mag_i / full_step_at) * step_limit`` with ``mag_i`` in [0, 1]
    (values outside are clipped, as a sigmoid unit never produces them; ``full_step_at`` is
    the rules' :attr:`~oscar_kit.reach.rules.ReachRules.full_step_at`, 1.0 for the paper);
    ``override > 0`` stops the arm. A direction or override activation within
    :data:`DEAD_BAND` of 0 counts as 0 (no turn, no stop).

    Raises:
        ControllerError: Wrong shape or non-finite values.
    """
    a = as_float_array(outputs, "an action vector", ControllerError)
    if a.shape != (7,):
        raise ControllerError(
            f"an action vector must have shape (7,) (design §4 order), got {a.shape}", a
        )
    if not np.all(np.isfinite(a)):
        raise ControllerError(f"an action vector must be finite, got {a.tolist()}", a)
    stop, dq = decode_actions(a[None, :], step_limit_rad, full_step_at)
    if stop[0]:
        return Action(np.zeros(3), stop=True)
    return Action(dq[0])


def decode_actions(
    outputs: FloatArray, step_limit_rad: float, full_step_at: float = 1.0
) -> tuple[npt.NDArray[np.bool_], FloatArray]:
    """Stops (n,) and joint steps (n, 3) [rad] of output activations (n, 7) in design §4 order.

    The rule of :func:`decode_action` for a batch (no checks: the caller has them).
    """
    stop = outputs[:, 6] > DEAD_BAND
    d = outputs[:, 0:6:2]
    sign = np.where(d > DEAD_BAND, 1.0, np.where(d < -DEAD_BAND, -1.0, 0.0))
    magnitude = np.clip(outputs[:, 1:6:2], 0.0, 1.0)
    if full_step_at != 1.0:
        magnitude = np.minimum(magnitude / full_step_at, 1.0)
    dq = sign * magnitude * step_limit_rad
    return stop, dq


def validate_action(action: object, n_controlled: int, step_limit_rad: float) -> Action:
    """Check a controller's action; raise :class:`ControllerError` with what is valid."""
    if not isinstance(action, Action):
        raise ControllerError(
            f"a controller must return an oscar_kit.Action, got {type(action).__name__}", action
        )
    dq = as_float_array(action.dq, "Action.dq", ControllerError)
    if action.stop:
        return action
    if dq.shape != (n_controlled,):
        raise ControllerError(
            f"Action.dq must have shape ({n_controlled},) (one step per controlled joint), "
            f"got shape {dq.shape}",
            action,
        )
    if not np.all(np.isfinite(dq)):
        raise ControllerError(f"Action.dq must be finite, got {dq.tolist()}", action)
    worst = float(np.max(np.abs(dq)))
    if worst > step_limit_rad * (1.0 + 1e-9):
        raise ControllerError(
            f"Action.dq moves a joint by {math.degrees(worst):.4g} deg; the step limit of this "
            f"task is {math.degrees(step_limit_rad):.4g} deg per move",
            action,
        )
    return action


__all__ = [
    "DEAD_BAND",
    "N_INPUTS",
    "OFFSET_CAPS",
    "PRIMARY_STEP_DEG",
    "SECONDARY_STEP_DEG",
    "TARGET_CAP_CM",
    "Action",
    "Controller",
    "Observation",
    "OffsetCap",
    "TwoStageController",
    "camera_offsets_m",
    "capped_offsets_cm",
    "check_handover_gate",
    "decode_action",
    "decode_actions",
    "validate_action",
]
