"""The hand-mode move, compiled (numba): kinematics, legality, the box broad phase, the sensors.

Why: a hand-mode move is a 3-joint forward kinematics, a floor test, a sphere-box test and six
ray-box slab tests. As numpy on small batches each of these is a dozen array operations of a
few microseconds of overhead each, so the lock-step loop spends most of its time dispatching;
compiled, a move costs well under a microsecond per arm. :class:`HandKernel` is that move for
:class:`~oscar_kit.reach.engine.Lockstep`; the numpy functions of :mod:`oscar_kit.world` stay
the reference and the fallback (full-arm mode, scenes with non-box obstacles, chains with
rotated joint placements, or no numba).

Equal to the numpy path bit for bit: every quantity is computed with the numpy code's
operations in its order. Elementwise products and sums are plain IEEE operations (numba does
not contract them into fused multiply-adds unless asked). Where the numpy code calls
``matmul`` (the sensor rays in each box frame, the target offset in the camera frame), numpy
sums the three products with fused multiply-adds in an order of its SIMD kernels; the kernel
uses LLVM's ``fma`` in the same order. Because that order belongs to the numpy build and the
CPU, :func:`hand_kernel` checks it on random data before the kernel is used and falls back to
numpy if it differs. The exact narrow phase stays python-fcl: the kernel only flags the
sphere-box pairs that come within the broad-phase margin, and the caller confirms them as the
numpy path does.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.world.contacts import BROAD_MARGIN_M, BatchContacts
from oscar_kit.world.sensors import SENSOR_DIRECTIONS, BatchSensors

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

#: Codes of :meth:`HandKernel.move` (refusals are the outcome codes of ``reach.rules``).
KERNEL_ALLOWED = -1
KERNEL_ILLEGAL = 1
#: The hand comes within the broad-phase margin of a box: python-fcl decides.
KERNEL_CONFIRM = -2

#: How a trial of :meth:`HandKernel.run_networks`'s compiled loop ended.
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


def row_norms(d: FloatArray) -> FloatArray | None:
    """Per row of ``d`` (n, 3), ``float(np.linalg.norm(d[i]))`` bit for bit; ``None`` where
    the compiled version cannot promise that (no numba, or this numpy sums differently)."""
    if not HAVE_NUMBA or not _sums_match():
        return None
    out = np.empty(len(d))
    _k()._row_norms(np.ascontiguousarray(d, dtype=np.float64), out)
    return out


class HandKernel:
    """The compiled hand-mode move for one :class:`~oscar_kit.world.model.World`.

    Args:
        contacts: The world's hand-mode contacts (their kinematics, hand body and boxes).
        sensors: The world's sensors.
    """

    def __init__(self, contacts: BatchContacts, sensors: BatchSensors) -> None:
        kin = contacts.kin
        joints = kin._joints
        self.parents = np.array([jt.parent for jt in joints], dtype=np.int64)
        self.axes = np.array([jt.axis for jt in joints], dtype=np.int64)
        self.trans = np.array([jt.translation for jt in joints], dtype=np.float64)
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

    def observe(
        self, hand: FloatArray, camera: FloatArray, target: FloatArray, scene: IntArray
    ) -> tuple[FloatArray, FloatArray]:
        """The capped camera-frame offsets [cm] (n, 3) and the sensors [cm] (n, 6)."""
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
            self.range_cm,
            TARGET_CAP_CM,
            offset_cm,
            sensors_cm,
        )
        return offset_cm, sensors_cm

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
    ) -> tuple[IntArray, FloatArray]:
        """Run every trial to its end, trial *i* moved by network *i* (the fused loop).

        ``q``, ``hand``, ``camera`` and ``moves`` are the trials' state now, updated in place
        (C-contiguous float64 / int64). Returns each trial's ``RUN_*`` end state and its last
        network outputs (n, 7).

        Two things differ from the step loop's arithmetic, both within rounding:

        * the forward pass sums each unit's inputs in order and takes the logistic as
          ``1 / (1 + exp(-x))`` with the C library's ``exp``, so its outputs equal
          :func:`oscar_kit.network.forward`'s (an ``einsum`` and numpy's SIMD ``tanh``) to a
          few units in the last place, not bit for bit;
        * the sphere-box contact is decided in closed form, as python-fcl's sphere-box test
          decides it, instead of by python-fcl.

        Kinematics, the sensors, the move rule and the floor are the bit-exact functions of
        :meth:`move` and :meth:`observe`.
        """
        from oscar_kit.controller import TARGET_CAP_CM

        n = len(q)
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
            self.range_cm,
            TARGET_CAP_CM,
        )
        return status, outputs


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
        want3 = np.array([float(np.linalg.norm(x)) for x in o])
        got3 = np.array(
            [float(np.sqrt(_fma_py(x[2], x[2], _fma_py(x[1], x[1], x[0] * x[0])))) for x in o]
        )
        _CHECKED["sums"] = bool(
            np.array_equal(got, want)
            and np.array_equal(got2, want2)
            and np.array_equal(got3, want3)
        )
    return _CHECKED["sums"]


def _fma_py(a: float, b: float, c: float) -> float:
    """``a * b + c`` rounded once, in exact rational arithmetic (for the self-check)."""
    from fractions import Fraction

    return float(Fraction(a) * Fraction(b) + Fraction(c))


def hand_kernel(contacts: BatchContacts, sensors: BatchSensors) -> HandKernel | None:
    """The compiled move for this world in hand mode, or ``None`` where numpy must run."""
    if not supported(contacts) or not _sums_match():
        return None
    return HandKernel(contacts, sensors)


__all__ = [
    "HAVE_NUMBA",
    "KERNEL_ALLOWED",
    "KERNEL_CONFIRM",
    "KERNEL_ILLEGAL",
    "RUN_COLLISION",
    "RUN_ILLEGAL",
    "RUN_MAX_MOVES",
    "RUN_NONFINITE",
    "RUN_STOPPED",
    "HandKernel",
    "hand_kernel",
    "row_norms",
    "supported",
]
