"""The moves, compiled (numba): kinematics, legality, the box broad phase, the sensors.

Why: a hand-mode move is a 3-joint forward kinematics, a floor test, a sphere-box test and six
ray-box slab tests. As numpy on small batches each of these is a dozen array operations of a
few microseconds of overhead each, so the lock-step loop spends most of its time dispatching;
compiled, a move costs well under a microsecond per arm. :class:`HandKernel` is that move for
:class:`~oscar_kit.reach.engine.Lockstep`. A full-arm move poses eight links and walks up to
~30 sub-steps of them against the boxes, the floor and each other; :class:`ArmKernel` does that
walk compiled (the kinematics, the sub-step count, the bounds on the motion of each link and
pair, the interval search, the broad phase and the floor) and leaves python-fcl only the pairs
within the broad-phase margin. The numpy functions of :mod:`oscar_kit.world` stay the reference
and the fallback (scenes with non-box obstacles, chains with rotated joint placements, links
that are not cylinders or spheres, or no numba).

Equal to the numpy path bit for bit, both moves: every quantity is computed with the numpy
code's operations in its order. Elementwise products and sums are plain IEEE operations (numba
does not contract them into fused multiply-adds unless asked). Where the numpy code calls
``matmul`` (the sensor rays in each box frame, the target offset in the camera frame, a
full-arm move's travel that sets its sub-step count), numpy sums the products with fused
multiply-adds in an order of its SIMD kernels; the kernels use LLVM's ``fma`` in the same
order. Because that order belongs to the numpy build and the CPU, :func:`hand_kernel` and
:func:`arm_kernel` check it on random data before a kernel is used and fall back to numpy if it
differs. The exact narrow phase stays python-fcl: the kernels only flag the pairs that come
within the broad-phase margin (the hand sphere and a box; in full-arm mode a link and a box, or
two links that are not adjacent, at one sub-step), and python-fcl confirms them as in the numpy
path, with the same poses. The outcome of every move (allowed, illegal, collision), and so the
refused and the final configuration of every trial, is the numpy path's; the full-arm tests
(``tests/test_compiled_arm.py``) require exact equality, not a tolerance. (The compiled
networks are the exception: the fused trial loop of :meth:`HandKernel.run_networks` and the
full-arm lock-step decisions of :meth:`ArmKernel.decide` share one forward pass, which rounds
differently from numpy's; see there.)
"""

from __future__ import annotations

import importlib
import importlib.util
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument
from oscar_kit.reach.rules import CODE_COLLISION, CODE_ILLEGAL
from oscar_kit.world.contacts import BROAD_MARGIN_M, FLOOR_SLACK_M, BatchContacts
from oscar_kit.world.kinematics import ChainKinematics
from oscar_kit.world.layout import SensorLayout, TrialNoise
from oscar_kit.world.motion import ALLOWED, BRANCHING, SINGLES, SUBSTEP_M, MoveChecker
from oscar_kit.world.sensors import SENSOR_DIRECTIONS, BatchSensors

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

#: Codes of :meth:`HandKernel.move` (refusals are the outcome codes of ``reach.rules``).
KERNEL_ALLOWED = -1
KERNEL_ILLEGAL = 1
#: The hand comes within the broad-phase margin of a box: python-fcl decides.
KERNEL_CONFIRM = -2
#: The full-arm walk outgrew its buffers: the numpy walk decides.
KERNEL_FALLBACK = -3
#: Shape kinds of :class:`ArmKernel`'s bodies.
SHAPE_CYLINDER = 0
SHAPE_SPHERE = 1

#: How a trial of :meth:`HandKernel.run_networks`'s compiled loop ended (``RUN_MOVE``: a
#: network's decision to move, in :meth:`ArmKernel`'s lock-step decisions).
RUN_MOVE = 0
RUN_STOPPED = 1
RUN_ILLEGAL = 2
RUN_MAX_MOVES = 3
RUN_COLLISION = 4
RUN_NONFINITE = 5

#: Whether numba is installed. It is imported, and the kernels compiled or loaded from numba's
#: on-disk cache (:mod:`oscar_kit.world._kernels`), only when a compiled move is first used.
HAVE_NUMBA = importlib.util.find_spec("numba") is not None


def _k() -> Any:
    """The module of numba functions (imported on first use)."""
    return importlib.import_module("oscar_kit.world._kernels")


def _k_arm() -> Any:
    """The module of the full-arm move's numba functions (imported on first use)."""
    return importlib.import_module("oscar_kit.world._arm_kernels")


def row_norms(d: FloatArray) -> FloatArray | None:
    """Per row of ``d`` (n, 3), ``float(np.linalg.norm(d[i]))`` bit for bit; ``None`` where
    the compiled version cannot promise that (no numba, or this numpy sums differently)."""
    fused = _norm_fuses() if HAVE_NUMBA else None
    if fused is None:
        return None
    out = np.empty(len(d))
    _k()._row_norms(np.ascontiguousarray(d, dtype=np.float64), out, fused)
    return out


def _writable(a: npt.ArrayLike, dtype: npt.DTypeLike) -> Any:
    """``a`` as a C-contiguous, writable array of ``dtype`` (copied only if it is not one):
    numba compiles a kernel anew for read-only arrays."""
    return np.require(a, dtype=dtype, requirements=["C", "W"])


def _chain_arrays(kin: ChainKinematics) -> tuple[IntArray, IntArray, FloatArray]:
    """The chain of aligned joints as arrays: parents, axes (0, 1, 2) and translations [m]."""
    joints = kin._joints
    return (
        np.array([jt.parent for jt in joints], dtype=np.int64),
        np.array([jt.axis for jt in joints], dtype=np.int64),
        np.array([jt.translation for jt in joints], dtype=np.float64),
    )


class _Observer:
    """What a compiled move observes with: the six hand sensors' boxes and rays in every scene
    (:class:`~oscar_kit.world.sensors.BatchSensors` as arrays) and the target offset's cap.

    Args:
        sensors: The world's sensors.
    """

    def __init__(self, sensors: BatchSensors) -> None:
        sb = sensors.boxes
        self.s_center = np.ascontiguousarray(sb.center)
        self.s_rot = np.ascontiguousarray(sb.rotation)
        self.s_half = np.ascontiguousarray(sb.half)
        self.s_floor = np.asarray(sensors.floor, dtype=np.bool_).copy()
        self.parallel = np.ascontiguousarray(sensors._parallel)
        self.safe_d = np.ascontiguousarray(sensors._safe_d)
        self.offsets = np.ascontiguousarray(sensors._offsets, dtype=np.float64)
        self.dirs_z = np.ascontiguousarray(SENSOR_DIRECTIONS[:, 2], dtype=np.float64)
        self.range_cm = float(sensors.range_cm)
        #: The six directions and the sphere radius [m] of rays in the hand's frame.
        self.dirs = np.ascontiguousarray(SENSOR_DIRECTIONS, dtype=np.float64)
        self.hand_radius_m = float(sensors.hand_radius_m)

    def observe(
        self,
        hand: FloatArray,
        camera: FloatArray,
        target: FloatArray,
        scene: IntArray,
        body_frame: bool = False,
        range_cm: float | None = None,
        cap_direction: bool = False,
        cap_cm: float | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """The capped camera-frame offsets [cm] (n, 3) and the six hand sensors' distances
        [cm] (n, 6): along world axes, or with ``body_frame`` along the hand's (camera) frame's
        axes, as :class:`~oscar_kit.world.layout.LayoutSensors` reads ``paper_camera`` (the
        camera frame is the hand's: the hand kernel needs them on one joint, unrotated).
        ``range_cm``: the sensors' range (the world's, 10 cm, if ``None``); ``cap_direction``:
        the offsets capped as a whole (``offset_cap="direction"``), not by component;
        ``cap_cm``: the cap [cm] (the paper's 10 cm if ``None``)."""
        from oscar_kit.controller import TARGET_CAP_CM

        n = len(hand)
        offset_cm, sensors_cm = np.empty((n, 3)), np.empty((n, 6))
        _k()._observe(
            np.ascontiguousarray(hand),
            np.ascontiguousarray(camera),
            np.ascontiguousarray(target),
            np.ascontiguousarray(scene, dtype=np.int64),
            self.offsets,
            self.dirs_z,
            self.s_floor,
            self.s_center,
            self.s_rot,
            self.s_half,
            self.parallel,
            self.safe_d,
            self.range_cm if range_cm is None else float(range_cm),
            TARGET_CAP_CM if cap_cm is None else float(cap_cm),
            bool(cap_direction),
            bool(body_frame),
            self.dirs,
            self.hand_radius_m,
            offset_cm,
            sensors_cm,
        )
        return offset_cm, sensors_cm

    def decide(
        self,
        rows: IntArray,
        hand: FloatArray,
        camera: FloatArray,
        target: FloatArray,
        scene: IntArray,
        w_in: FloatArray,
        w_out: FloatArray,
        step_rad: float,
        full_step_at: float = 1.0,
    ) -> tuple[IntArray, FloatArray, FloatArray]:
        """One lock-step decision of the running trials ``rows`` (rows of the batch's
        ``target`` (B, 3), ``scene`` (B,) and networks ``w_in`` (B, 16, 9), ``w_out``
        (B, 7, 16); copied unless C-contiguous, writable float64), at ``hand`` (m, 3) and ``camera``
        (m, 3, 3): the paper's sensors, the network's forward pass and the action rule in one
        compiled loop. Returns ``(status, outputs, dq)``: ``RUN_MOVE``, ``RUN_STOPPED`` or
        ``RUN_NONFINITE`` (m,), the outputs (m, 7) and the joint steps [rad] (m, nc), zero in
        rows that do not move. The forward pass is the fused hand loop's (equal to numpy's to
        rounding, see :meth:`HandKernel.run_networks`)."""
        from oscar_kit.controller import TARGET_CAP_CM

        m = len(rows)
        status = np.empty(m, dtype=np.int64)
        outputs = np.zeros((m, w_out.shape[1]))
        dq = np.zeros((m, (w_out.shape[1] - 1) // 2))
        _k()._observe_decide(
            _writable(rows, dtype=np.int64),
            np.ascontiguousarray(hand),
            np.ascontiguousarray(camera),
            _writable(target, dtype=np.float64),
            _writable(scene, dtype=np.int64),
            _writable(w_in, dtype=np.float64),
            _writable(w_out, dtype=np.float64),
            float(step_rad),
            float(full_step_at),
            dq.shape[1],
            self.offsets,
            self.dirs_z,
            self.s_floor,
            self.s_center,
            self.s_rot,
            self.s_half,
            self.parallel,
            self.safe_d,
            self.range_cm,
            TARGET_CAP_CM,
            False,
            outputs,
            dq,
            status,
        )
        return status, outputs, dq


def decide_inputs(
    rows: IntArray,
    x: FloatArray,
    w_in: FloatArray,
    w_out: FloatArray,
    step_rad: float,
    full_step_at: float = 1.0,
) -> tuple[IntArray, FloatArray, FloatArray]:
    """:meth:`_Observer.decide` on given inputs ``x`` (m, inputs), any sensor layout's."""
    m = len(rows)
    status = np.empty(m, dtype=np.int64)
    outputs = np.zeros((m, w_out.shape[1]))
    dq = np.zeros((m, (w_out.shape[1] - 1) // 2))
    _k()._decide(
        _writable(rows, dtype=np.int64),
        _writable(x, dtype=np.float64),
        _writable(w_in, dtype=np.float64),
        _writable(w_out, dtype=np.float64),
        float(step_rad),
        float(full_step_at),
        dq.shape[1],
        outputs,
        dq,
        status,
    )
    return status, outputs, dq


class HandKernel(_Observer):
    """The compiled hand-mode move for one :class:`~oscar_kit.world.model.World`.

    Args:
        contacts: The world's hand-mode contacts (their kinematics, hand body and boxes).
        sensors: The world's sensors.
    """

    def __init__(self, contacts: BatchContacts, sensors: BatchSensors) -> None:
        super().__init__(sensors)
        self.parents, self.axes, self.trans = _chain_arrays(contacts.kin)
        att = contacts.attachments[contacts.hand_body()]
        self.joint = int(att.joint)
        self.upto = int(max(contacts._upto, contacts._camera.joint))
        self.offset = np.asarray(att.placements[0][1], dtype=np.float64).copy()
        self.radius = float(contacts.capsule_radius[contacts.hand_body()])
        robot = contacts.robot
        self.ctrl = np.array(robot.controlled, dtype=np.int64)
        self.lower = np.asarray(robot.lower, dtype=np.float64).copy()
        self.upper = np.asarray(robot.upper, dtype=np.float64).copy()
        boxes = contacts.boxes
        self.floor = np.asarray(contacts.floor, dtype=np.bool_).copy()
        self.center = np.ascontiguousarray(boxes.center)
        self.brot = np.ascontiguousarray(boxes.rotation)
        self.half = np.ascontiguousarray(boxes.half)

    def poses(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Hand positions (n, 3) [m] and camera frames (n, 3, 3) of configurations (n, nq)."""
        n = len(q)
        hand, camera = np.empty((n, 3)), np.empty((n, 3, 3))
        _k()._hand_poses(
            np.ascontiguousarray(q),
            self.parents,
            self.axes,
            self.trans,
            self.upto,
            self.joint,
            self.offset,
            hand,
            camera,
        )
        return hand, camera

    def starts_clear(self, q: FloatArray, scene: IntArray) -> bool:
        """Whether every configuration of ``q`` is certainly a legal, free start (within the
        limits, above the floor, no box within the broad-phase margin); ``False`` leaves the
        exact check to the caller."""
        zero = np.zeros((len(q), len(self.ctrl)))
        return bool(np.all(self.move(q, zero, scene, False)[3] == KERNEL_ALLOWED))

    def move(
        self, q_from: FloatArray, dq: FloatArray, scene: IntArray, saturate: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray, IntArray, BoolArray]:
        """Apply and check moves: ``(q_to, hand, camera, code, flags)``.

        ``code`` is :data:`KERNEL_ALLOWED`, :data:`KERNEL_ILLEGAL` (limits or floor) or
        :data:`KERNEL_CONFIRM` (``flags`` (n, boxes) marks the boxes python-fcl must settle).
        """
        n = len(q_from)
        nbox = self.center.shape[1]
        q_to = np.empty_like(q_from)
        hand, camera = np.empty((n, 3)), np.empty((n, 3, 3))
        code = np.empty(n, dtype=np.int64)
        flags = np.empty((n, nbox), dtype=np.bool_)
        _k()._move(
            np.ascontiguousarray(q_from),
            np.ascontiguousarray(dq, dtype=np.float64),
            self.ctrl,
            self.lower,
            self.upper,
            saturate,
            self.parents,
            self.axes,
            self.trans,
            self.upto,
            self.joint,
            self.offset,
            np.ascontiguousarray(scene, dtype=np.int64),
            self.floor,
            self.radius,
            self.center,
            self.brot,
            self.half,
            BROAD_MARGIN_M,
            q_to,
            hand,
            camera,
            code,
            flags,
        )
        return q_to, hand, camera, code, flags

    def run_networks(
        self,
        q: FloatArray,
        hand: FloatArray,
        camera: FloatArray,
        moves: IntArray,
        target: FloatArray,
        scene: IntArray,
        w_in: FloatArray,
        w_out: FloatArray,
        step_rad: float,
        max_moves: int,
        saturate: bool,
        proximity: bool = False,
        body_frame: bool = False,
        range_cm: float | None = None,
        joint_inputs: bool = False,
        cap_direction: bool = False,
        noise: TrialNoise | None = None,
        bias_input: bool = False,
        cap_cm: float | None = None,
        full_step_at: float = 1.0,
    ) -> tuple[IntArray, FloatArray]:
        """Run every trial to its end, trial *i* moved by network *i* (the fused loop).

        ``q``, ``hand``, ``camera`` and ``moves`` are the trials' state now, updated in place
        (C-contiguous float64 / int64). Returns each trial's ``RUN_*`` end state and its last
        network outputs (n, 7). ``proximity``: the sensors read as the range minus their
        distance (the ``"proximity"`` reading of a layout with the paper's sensors);
        ``body_frame``: along the hand's frame's axes (``paper_camera``, :meth:`observe`);
        ``range_cm``: the sensors' range (the world's, 10 cm, if ``None``); ``joint_inputs``:
        the networks also read the controlled joints' angles [rad], after the sensors (12
        inputs); ``cap_direction``: the offsets capped as a whole (``offset_cap="direction"``);
        ``noise``: the trials' sensor noise (row *i* trial *i*'s, :class:`TrialNoise
        <oscar_kit.world.layout.TrialNoise>`), applied to the distances before the reading,
        bit for bit as the step loop applies it; ``bias_input``: the networks' last input is
        the constant :data:`~oscar_kit.controller.BIAS_INPUT`; ``cap_cm``: the offsets' cap
        [cm] (the paper's 10 cm if ``None``).

        Two things differ from the step loop's arithmetic, both within rounding:

        * the forward pass (``_kernels._decide_row``, shared with :meth:`ArmKernel.decide`)
          sums each unit's inputs in order and takes the logistic as ``0.5 (1 + t)`` with
          ``t = 1 - 2 / (exp(x) + 1)`` (the C library's ``exp``), so its outputs equal
          :func:`oscar_kit.network.forward`'s (an ``einsum`` and numpy's SIMD ``tanh``) to a
          few units in the last place, not bit for bit;
        * the sphere-box contact is decided in closed form, as python-fcl's sphere-box test
          decides it, instead of by python-fcl.

        Kinematics, the sensors, the move rule and the floor are the bit-exact functions of
        :meth:`move` and :meth:`observe`.
        """
        from oscar_kit.controller import BIAS_INPUT, TARGET_CAP_CM

        n = len(q)
        n_in = 9 + (len(self.ctrl) if joint_inputs else 0) + int(bias_input)
        if np.ndim(w_in) != 3 or np.shape(w_in)[2] != n_in:
            raise InvalidArgument(
                f"the fused loop runs networks of {n_in} inputs here, w_in (n, hidden, "
                f"{n_in}); got w_in of shape {np.shape(w_in)}"
            )
        status = np.zeros(n, dtype=np.int64)
        outputs = np.zeros((n, w_out.shape[1]))
        _k()._run_networks(
            q,
            hand,
            camera,
            moves,
            status,
            np.empty_like(q),
            np.empty_like(hand),
            np.empty_like(camera),
            np.zeros((n, self.center.shape[1]), dtype=np.bool_),
            outputs,
            np.ascontiguousarray(target, dtype=np.float64),
            np.ascontiguousarray(scene, dtype=np.int64),
            np.ascontiguousarray(w_in, dtype=np.float64),
            np.ascontiguousarray(w_out, dtype=np.float64),
            float(step_rad),
            float(full_step_at),
            int(max_moves),
            self.ctrl,
            self.lower,
            self.upper,
            saturate,
            self.parents,
            self.axes,
            self.trans,
            self.upto,
            self.joint,
            self.offset,
            self.floor,
            self.radius,
            self.center,
            self.brot,
            self.half,
            BROAD_MARGIN_M,
            self.offsets,
            self.dirs_z,
            self.s_floor,
            self.s_center,
            self.s_rot,
            self.s_half,
            self.parallel,
            self.safe_d,
            self.range_cm if range_cm is None else float(range_cm),
            TARGET_CAP_CM if cap_cm is None else float(cap_cm),
            bool(cap_direction),
            bool(proximity),
            bool(body_frame),
            self.dirs,
            self.hand_radius_m,
            bool(joint_inputs),
            float(BIAS_INPUT) if bias_input else np.nan,
            noise is not None,
            np.zeros((n, 1, 6)) if noise is None else np.ascontiguousarray(noise.noise_cm),
            np.zeros((n, 1, 6), np.bool_) if noise is None else np.ascontiguousarray(noise.missed),
            True if noise is None else bool(noise.when_clear),
        )
        return status, outputs

    def reads(self, layout: SensorLayout) -> bool:
        """Whether :meth:`observe` and :meth:`run_networks` read ``layout``'s sensors: the
        paper's six hand sensors, noise-free, at any range (passed as ``range_cm``), in either
        reading, along world axes or in the hand's frame (the latter where this numpy sums
        :class:`~oscar_kit.world.layout.LayoutSensors`' rays as the kernel does)."""
        frame = layout.hand_six_frame
        if frame == "body":
            return _layout_sums_match(1, np.zeros(6, dtype=np.int64), self.dirs)
        return frame == "world"


def supported(contacts: BatchContacts) -> bool:
    """Whether the compiled move covers this world and mode (else the numpy path runs)."""
    if not HAVE_NUMBA or contacts.mode != "hand" or contacts.n_bodies != 1:
        return False
    if any(meshes for meshes in contacts.boxes.meshes):
        return False
    if any(jt.axis < 0 or jt.rotation is not None for jt in contacts.kin._joints):
        return False
    att = contacts.attachments[contacts.hand_body()]
    camera = contacts._camera
    plain = [att, camera]
    if any(len(a.placements) != 1 or a.placements[0][0] is not None for a in plain):
        return False
    if camera.joint != att.joint or contacts._kinds[contacts.hand_body()] != "sphere":
        return False
    return bool(contacts.floor_checked[contacts.hand_body()])


_CHECKED: dict[str, bool] = {}
#: The order this machine's BLAS sums a dot product in, by product: ``True`` fused
#: multiply-adds, ``False`` plain ones (both in index order), ``None`` neither.
_FUSES: dict[str, bool | None] = {}


def _sums_match() -> bool:
    """Whether this numpy build sums the kernel's ``matmul`` products in the kernel's order."""
    if "sums" not in _CHECKED:
        from oscar_kit.controller import camera_offsets_m

        rng = np.random.default_rng(12345)
        v, rot = rng.normal(size=(64, 3)), rng.normal(size=(64, 3, 3))
        want = camera_offsets_m(v, rot)
        got = np.empty_like(want)
        for r in range(64):
            for k in range(3):
                got[r, k] = _fma_py(
                    v[r, 2], rot[r, 2, k], _fma_py(v[r, 0], rot[r, 0, k], v[r, 1] * rot[r, 1, k])
                )
        o, b = rng.normal(size=(384, 3)), rng.normal(size=(3, 3))
        want2 = o @ b
        got2 = np.array(
            [
                [
                    _fma_py(o[i, 2], b[2, c], _fma_py(o[i, 1], b[1, c], o[i, 0] * b[0, c]))
                    for c in range(3)
                ]
                for i in range(len(o))
            ]
        )
        _CHECKED["sums"] = bool(np.array_equal(got, want) and np.array_equal(got2, want2))
    return _CHECKED["sums"]


def _norm_fuses() -> bool | None:
    """How this machine's ``np.linalg.norm`` sums a 3-vector's squares: ``True`` with fused
    multiply-adds in index order, ``False`` with plain products and sums in index order,
    ``None`` in another order (then the row norms stay numpy's).

    The order is the BLAS dot product's, and it differs between CPUs of one numpy build."""
    if "norm" not in _FUSES:
        o = np.random.default_rng(54321).normal(size=(384, 3))
        want = np.array([float(np.linalg.norm(x)) for x in o])
        fused = np.array(
            [float(np.sqrt(_fma_py(x[2], x[2], _fma_py(x[1], x[1], x[0] * x[0])))) for x in o]
        )
        plain = np.sqrt(o[:, 0] * o[:, 0] + o[:, 1] * o[:, 1] + o[:, 2] * o[:, 2])
        _FUSES["norm"] = _order_of(want, fused, plain)
    return _FUSES["norm"]


def _order_of(want: FloatArray, fused: FloatArray, plain: FloatArray) -> bool | None:
    """``True`` if numpy's results ``want`` equal the fused order's, ``False`` if the plain
    order's, ``None`` if neither's (bit for bit)."""
    if np.array_equal(fused, want):
        return True
    return False if np.array_equal(plain, want) else None


def _fma_py(a: float, b: float, c: float) -> float:
    """``a * b + c`` rounded once, in exact rational arithmetic (for the self-check)."""
    from fractions import Fraction

    return float(Fraction(a) * Fraction(b) + Fraction(c))


def hand_kernel(contacts: BatchContacts, sensors: BatchSensors) -> HandKernel | None:
    """The compiled move for this world in hand mode, or ``None`` where numpy must run."""
    if not supported(contacts) or not _sums_match():
        return None
    return HandKernel(contacts, sensors)


class ArmKernel(_Observer):
    """The compiled full-arm move for one :class:`~oscar_kit.world.model.World`.

    The kernel applies the moves, poses every link at the end configuration, and walks each
    move's sub-steps as :meth:`MoveChecker.check <oscar_kit.world.motion.MoveChecker.check>`
    does (the same sub-step count and configurations, the same bounds and broad phase); the
    floor is decided in the kernel, and the (body, box) and self pairs it keeps within the
    broad-phase margin are settled by python-fcl, earliest sub-step first, as in numpy.

    Args:
        mover: The world's full-arm move rule (its contacts, lever arms and bounds).
        sensors: The world's sensors.
    """

    #: Intervals the walk of one move may hold at once before the numpy walk takes it over
    #: (the depth-first search holds at most ~5 per halving of the sub-steps).
    stack_depth = 512

    def __init__(self, mover: MoveChecker, sensors: BatchSensors) -> None:
        super().__init__(sensors)
        contacts = mover.contacts
        if contacts._offsets is None or mover.lever_arms_m is None:
            raise InvalidArgument("the compiled full-arm move needs a full-arm move rule")
        self.mover, self.contacts = mover, contacts
        parents, axes, trans = _chain_arrays(contacts.kin)
        body_joint = np.array([a.joint for a in contacts.attachments], dtype=np.int64)

        def f64(a: npt.ArrayLike) -> FloatArray:
            return _writable(a, dtype=np.float64)

        self.chain = (
            parents,
            axes,
            trans,
            body_joint,
            f64(contacts._offsets),
            f64(contacts.half_length),
        )
        self.upto = int(max(contacts._upto, contacts._camera.joint))
        self.hand_body = int(contacts.hand_body())
        self.cam_joint = int(contacts._camera.joint)
        kind = [SHAPE_SPHERE if k == "sphere" else SHAPE_CYLINDER for k in contacts._kinds]
        self.shapes = (
            np.array(kind, dtype=np.int64),
            f64(contacts._cyl_r),
            f64(contacts._cyl_half),
            f64(contacts.bound_radius),
            f64(contacts.capsule_radius),
            _writable(contacts._pair_a, dtype=np.int64),
            _writable(contacts._pair_b, dtype=np.int64),
        )
        self.floor_checked = np.asarray(contacts.floor_checked, dtype=np.bool_).copy()
        b = contacts.boxes
        self.boxes = (f64(b.center), f64(b.rotation), f64(b.half), f64(b.radius))
        self.box_valid = _writable(b.index >= 0, dtype=np.bool_)
        self.floor = np.asarray(contacts.floor, dtype=np.bool_).copy()
        self.lever = f64(mover.lever_arms_m)
        self.rho, self.rho_pair = f64(mover.rho), f64(mover.rho_pair)
        self.consts = (BROAD_MARGIN_M, FLOOR_SLACK_M, SUBSTEP_M, BRANCHING, SINGLES)
        #: Whether numpy's travel product fuses its multiply-adds on this machine.
        self.travel_fuses = bool(_travel_fuses(mover))
        #: Pairs one sub-step can keep: every (body, box) and every self pair.
        self.n_candidates = contacts.n_bodies * b.center.shape[1] + len(contacts.self_pairs)
        robot = contacts.robot
        self.ctrl = np.array(robot.controlled, dtype=np.int64)
        self.lower = f64(robot.lower).copy()
        self.upper = f64(robot.upper).copy()
        self._readers: dict[SensorLayout, LayoutReader | None] = {}

    def layout_reader(self, layout: SensorLayout) -> LayoutReader | None:
        """The (cached) compiled reader of ``layout``'s noise-free sensors on this arm, or
        ``None`` where numpy must read them (this numpy build sums differently)."""
        key = layout.without_noise()
        if key not in self._readers:
            reader = LayoutReader(self, key)
            self._readers[key] = reader if reader.matches_numpy() else None
        return self._readers[key]

    def poses(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Hand positions (n, 3) [m] and camera frames (n, 3, 3) of configurations (n, nq)."""
        n = len(q)
        hand, camera = np.empty((n, 3)), np.empty((n, 3, 3))
        _k_arm()._arm_poses(
            _writable(q, dtype=np.float64),
            self.chain,
            self.upto,
            self.hand_body,
            self.cam_joint,
            hand,
            camera,
        )
        return hand, camera

    def walk(
        self,
        q_from: FloatArray,
        dq: FloatArray,
        scene: IntArray,
        saturate: bool,
        pairs: IntArray | None = None,
        start: IntArray | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, IntArray, _Walked]:
        """The compiled part of :meth:`move`: ``(q_to, hand, camera, code, walked)`` with the
        kernel codes of ``_arm_kernels._arm_move``, walking from sub-step ``start`` (1 if
        ``None``) with the self pairs ``pairs`` (all if ``None``)."""
        n = len(q_from)
        nb = self.contacts.n_bodies
        pair_on = np.zeros(len(self.contacts.self_pairs), dtype=np.bool_)
        pair_on[slice(None) if pairs is None else np.asarray(pairs, dtype=np.int64)] = True
        first = np.ones(n, dtype=np.int64) if start is None else start
        q_to = np.empty((n, q_from.shape[1]))
        hand, camera = np.empty((n, 3)), np.empty((n, 3, 3))
        code = np.empty(n, dtype=np.int64)
        walked = _Walked(
            np.empty(n, dtype=np.int64),
            np.empty(n, dtype=np.int64),
            np.empty(n, dtype=np.int64),
            np.empty((n, self.n_candidates, 3), dtype=np.int64),
            np.empty((n, nb, 3, 3)),
            np.empty((n, nb, 3)),
        )
        _k_arm()._arm_move(
            _writable(q_from, dtype=np.float64),
            _writable(dq, dtype=np.float64),
            _writable(scene, dtype=np.int64),
            _writable(first, dtype=np.int64),
            pair_on,
            bool(saturate),
            self.ctrl,
            self.lower,
            self.upper,
            self.chain,
            self.upto,
            self.hand_body,
            self.cam_joint,
            self.shapes,
            self.floor_checked,
            self.boxes,
            self.box_valid,
            self.floor,
            self.lever,
            self.rho,
            self.rho_pair,
            (*self.consts, int(self.stack_depth), self.travel_fuses),
            q_to,
            hand,
            camera,
            code,
            walked.nsub,
            walked.at,
            walked.ncand,
            walked.cand,
            walked.rotation,
            walked.translation,
        )
        return q_to, hand, camera, code, walked

    def starts_clear(self, q: FloatArray, scene: IntArray) -> bool:
        """Whether every configuration of ``q`` is certainly a legal, free start (within the
        limits, above the floor, nothing within the broad-phase margin, every self pair
        checked); ``False`` leaves the exact check to the caller."""
        zero = np.zeros((len(q), len(self.ctrl)))
        return bool(np.all(self.walk(q, zero, scene, False)[3] == KERNEL_ALLOWED))

    def move(
        self,
        q_from: FloatArray,
        dq: FloatArray,
        scene: IntArray,
        saturate: bool,
        pairs: IntArray | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, IntArray]:
        """Apply and check moves: ``(q_to, hand, camera, code)``, ``code`` the outcome code of
        :meth:`MoveChecker.check <oscar_kit.world.motion.MoveChecker.check>` (``ALLOWED``,
        ``CODE_ILLEGAL`` or ``CODE_COLLISION``) for the self pairs ``pairs`` (all if ``None``).

        The kernel walks each move to its first sub-step that is below the floor (illegal) or
        has pairs within the broad-phase margin; python-fcl settles those pairs (a collision
        if it confirms one), and the moves it clears walk on from the next sub-step.
        """
        q_to, hand, camera, kcode, walked = self.walk(q_from, dq, scene, saturate, pairs)
        code = np.where(kcode == KERNEL_ILLEGAL, CODE_ILLEGAL, ALLOWED).astype(np.int64)
        rows, kc = np.arange(len(q_from)), kcode
        while True:
            confirm = np.flatnonzero(kc == KERNEL_CONFIRM)
            fallback = rows[kc == KERNEL_FALLBACK]
            if len(fallback):
                c = self.contacts
                code[fallback] = self.mover.check(
                    q_from[fallback],
                    q_to[fallback],
                    c.body_poses(q_from[fallback]),
                    c.body_poses(q_to[fallback]),
                    scene[fallback],
                    pairs,
                )
            if not len(confirm):
                return q_to, hand, camera, code
            touching = self._touching(scene[rows[confirm]], walked, confirm)
            code[rows[confirm[touching]]] = CODE_COLLISION
            again = confirm[~touching]
            if not len(again):
                return q_to, hand, camera, code
            rows, start = rows[again], walked.at[again] + 1
            _, _, _, kc, walked = self.walk(
                q_from[rows], dq[rows], scene[rows], saturate, pairs, start
            )
            code[rows] = np.where(kc == KERNEL_ILLEGAL, CODE_ILLEGAL, ALLOWED)

    def _touching(self, scene: IntArray, walked: _Walked, confirm: IntArray) -> BoolArray:
        """Per move ``confirm`` (rows of ``walked``), whether python-fcl confirms one of the
        pairs the kernel kept at its sub-step, with the bodies' poses there."""
        checkers, pairs = self.contacts.checkers, self.contacts.self_pairs
        index = self.contacts.boxes.index
        out = np.zeros(len(confirm), dtype=np.bool_)
        for i, r in enumerate(confirm.tolist()):
            s = int(scene[i])
            rot, pos = walked.rotation[r], walked.translation[r]
            for kind, item, box in walked.cand[r, : walked.ncand[r]].tolist():
                if kind == 0:
                    hit = checkers[s].body_touches_obstacle(
                        item, int(index[s, box]), rot[item], pos[item]
                    )
                else:
                    a, b = pairs[item]
                    hit = checkers[s].bodies_touch(item, rot[a], pos[a], rot[b], pos[b])
                if hit:
                    out[i] = True
                    break
        return out


class LayoutReader:
    """A sensor layout's noise-free readings, compiled, for the arm and scenes of an
    :class:`ArmKernel` (box obstacles and the floor): the body poses, the rays and their slab
    and floor tests of :class:`~oscar_kit.world.layout.LayoutSensors` in one loop, equal to it
    bit for bit (its ``einsum`` and ``matmul`` sums in their order, checked by
    :meth:`matches_numpy` before use).

    Args:
        kernel: The full-arm kernel (its chain, boxes and floors).
        layout: The layout (its noise is not applied here).
    """

    def __init__(self, kernel: ArmKernel, layout: SensorLayout) -> None:
        from oscar_kit.world.layout import LayoutSensors

        contacts = kernel.contacts
        numpy_reader = LayoutSensors(
            kernel.mover.contacts.scenes, layout, contacts.body_names, contacts.capsule_radius
        )
        self.kernel, self.layout = kernel, layout
        self.body = _writable(numpy_reader.body, dtype=np.int64)
        self.along = _writable(numpy_reader.along, dtype=np.float64)
        self.radius = _writable(numpy_reader.radius, dtype=np.float64)
        self.directions = _writable(numpy_reader.directions, dtype=np.float64)
        self.in_body = _writable(numpy_reader.in_body, dtype=np.bool_)
        self.range_cm = float(numpy_reader.range_cm)
        bx = numpy_reader.boxes
        self.boxes = tuple(
            _writable(a, dtype=np.float64) for a in (bx.center, bx.rotation, bx.half)
        )
        self.valid = _writable(bx.index >= 0, dtype=np.bool_)
        self.floor = _writable(numpy_reader.floor, dtype=np.bool_)

    def read_cm(self, q: FloatArray, scene: IntArray) -> FloatArray:
        """Noise-free readings [cm] (n, S) at configurations ``q`` (n, nq) in scenes ``scene``."""
        k = self.kernel
        out = np.empty((len(q), len(self.body)))
        _k_arm()._layout_read(
            _writable(q, dtype=np.float64),
            _writable(scene, dtype=np.int64),
            k.chain,
            k.upto,
            self.body,
            self.along,
            self.radius,
            self.directions,
            self.in_body,
            self.floor,
            *self.boxes,
            self.valid,
            self.range_cm,
            out,
        )
        return out

    def matches_numpy(self) -> bool:
        """Whether this numpy build sums the reader's ``einsum`` (body-frame directions) and
        ``matmul`` (rays in the box frames) as the kernel does, for this layout's shapes."""
        if not _sums_match():
            return False
        return _layout_sums_match(self.kernel.contacts.n_bodies, self.body, self.directions)


def _layout_sums_match(n_bodies: int, body: IntArray, directions: FloatArray) -> bool:
    """Whether this numpy build sums :class:`~oscar_kit.world.layout.LayoutSensors`' ``einsum``
    (body-frame directions, ``(r0 d0 + r2 d2) + r1 d1``) and ``matmul`` (rays in the box
    frames, fused multiply-adds in index order) as the compiled readers do, for sensors on
    bodies ``body`` (S,) of an arm of ``n_bodies`` bodies along ``directions`` (S, 3); checked
    once per shape and directions."""
    key = f"layout {n_bodies} {body.tolist()} {directions.tolist()}"
    if key in _CHECKED:
        return _CHECKED[key]
    rng = np.random.default_rng(77)
    n_s = len(body)
    rot = rng.normal(size=(32, n_bodies, 3, 3))
    r = rot[:, body]
    d = directions
    want = np.einsum("nsij,sj->nsi", r, d)
    got = (r[..., 0] * d[None, :, None, 0] + r[..., 2] * d[None, :, None, 2]) + (
        r[..., 1] * d[None, :, None, 1]
    )
    o, b = rng.normal(size=(4, n_s, 3)), rng.normal(size=(3, 3))
    want2 = o @ b
    got2 = np.array(
        [
            [
                [_fma_py(x[2], b[2, c], _fma_py(x[1], b[1, c], x[0] * b[0, c])) for c in range(3)]
                for x in row
            ]
            for row in o
        ]
    )
    _CHECKED[key] = bool(np.array_equal(want, got) and np.array_equal(want2, got2))
    return _CHECKED[key]


@dataclass(frozen=True)
class _Walked:
    """Where the kernel's walk of each move stopped: its sub-step count, the sub-step it
    stopped at, and there the pairs for python-fcl and the bodies' poses."""

    nsub: IntArray
    at: IntArray
    ncand: IntArray
    cand: IntArray  # (n, pairs, 3): kind (0 body-box, 1 self pair), body or pair, box slot
    rotation: FloatArray  # (n, bodies, 3, 3)
    translation: FloatArray  # (n, bodies, 3)


def supported_arm(mover: MoveChecker) -> bool:
    """Whether the compiled full-arm move covers this world (else the numpy path runs): box
    obstacles, an arm of axis-aligned joints without rotated placements, cylinder and sphere
    links each attached to its joint by one translation, and a camera frame that is not
    rotated against its joint."""
    contacts = mover.contacts
    if not HAVE_NUMBA or contacts.mode != "full_arm" or mover.lever_arms_m is None:
        return False
    if any(meshes for meshes in contacts.boxes.meshes):
        return False
    if any(jt.axis < 0 or jt.rotation is not None for jt in contacts.kin._joints):
        return False
    if contacts._offsets is None or any(k not in ("cylinder", "sphere") for k in contacts._kinds):
        return False
    return all(r is None for r, _ in contacts._camera.placements)


def _travel_fuses(mover: MoveChecker) -> bool | None:
    """How this numpy build sums :meth:`MoveChecker.substeps`'s travel, in joint order:
    ``True`` with fused multiply-adds, ``False`` with plain ones, ``None`` otherwise (then
    numpy moves). The order is the BLAS dot product's, and it differs between CPUs."""
    lever = mover.lever_arms_m
    if lever is None:
        return None
    key = f"travel {lever.tolist()}"
    if key not in _FUSES:
        rng = np.random.default_rng(2024)
        adq = np.abs(rng.normal(size=(256, len(lever)))) * rng.uniform(1e-4, 1.0, size=(256, 1))
        adq[::5, 0] = 0.0
        want = np.matmul(adq[:, None, :], lever[:, None])[:, 0, 0]
        fused, plain = np.empty(len(adq)), np.empty(len(adq))
        for r, row in enumerate(adq):
            acc = acc_plain = float(row[0] * lever[0])
            for k in range(1, len(lever)):
                acc = _fma_py(float(row[k]), float(lever[k]), acc)
                acc_plain = acc_plain + float(row[k]) * float(lever[k])
            fused[r], plain[r] = acc, acc_plain
        _FUSES[key] = _order_of(want, fused, plain)
    return _FUSES[key]


def arm_kernel(mover: MoveChecker, sensors: BatchSensors) -> ArmKernel | None:
    """The compiled move for this world in full-arm mode, or ``None`` where numpy must run."""
    if not supported_arm(mover) or not _sums_match() or _travel_fuses(mover) is None:
        return None
    return ArmKernel(mover, sensors)


__all__ = [
    "HAVE_NUMBA",
    "KERNEL_ALLOWED",
    "KERNEL_CONFIRM",
    "KERNEL_FALLBACK",
    "KERNEL_ILLEGAL",
    "RUN_COLLISION",
    "RUN_ILLEGAL",
    "RUN_MAX_MOVES",
    "RUN_MOVE",
    "RUN_NONFINITE",
    "RUN_STOPPED",
    "SHAPE_CYLINDER",
    "SHAPE_SPHERE",
    "ArmKernel",
    "HandKernel",
    "LayoutReader",
    "arm_kernel",
    "decide_inputs",
    "hand_kernel",
    "row_norms",
    "supported",
    "supported_arm",
]
