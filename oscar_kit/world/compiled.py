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

import math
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

try:  # numba is optional: without it the numpy path runs
    from llvmlite import ir
    from numba import njit, types
    from numba.extending import intrinsic

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only without numba
    HAVE_NUMBA = False


if HAVE_NUMBA:

    def _fma_typer(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
        """``a * b + c`` rounded once (LLVM's ``fma``)."""
        sig = types.float64(types.float64, types.float64, types.float64)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            double = ir.DoubleType()
            fnty = ir.FunctionType(double, [double, double, double])
            fn = builder.module.declare_intrinsic("llvm.fma", [double], fnty)
            return builder.call(fn, args)

        return sig, codegen

    _fma: Any = intrinsic(_fma_typer)

    @njit(cache=True)
    def _fk_row(
        q: FloatArray,
        parents: IntArray,
        axes: IntArray,
        trans: FloatArray,
        upto: int,
        rot: FloatArray,
        pos: FloatArray,
    ) -> None:
        """Joint poses 1..upto of one configuration into ``rot`` (J+1, 3, 3), ``pos`` (J+1, 3),
        as ``ChainKinematics.joint_poses`` composes them (aligned joints, translation-only
        placements)."""
        for a in range(3):
            pos[0, a] = 0.0
            for b in range(3):
                rot[0, a, b] = 1.0 if a == b else 0.0
        for idx in range(upto):
            jid = idx + 1
            p = parents[idx]
            if p == 0:
                for a in range(3):
                    pos[jid, a] = trans[idx, a]
            else:
                # parent.translation + _apply_const(parent.rotation, translation)
                for a in range(3):
                    acc = 0.0
                    have = False
                    for k in range(3):
                        v = trans[idx, k]
                        if v != 0.0:
                            term = rot[p, a, k] * v
                            if have:
                                acc = acc + term
                            else:
                                acc = term
                                have = True
                    pos[jid, a] = pos[p, a] + acc
            angle = q[idx]
            axis = axes[idx]
            if angle == 0.0:  # a joint at zero rotates by the identity
                for a in range(3):
                    for b in range(3):
                        rot[jid, a, b] = rot[p, a, b] if p != 0 else (1.0 if a == b else 0.0)
                continue
            c = math.cos(angle)
            s = math.sin(angle)
            i, j = (1, 2) if axis == 0 else ((2, 0) if axis == 1 else (0, 1))
            if p == 0:  # _aligned_rotation
                for a in range(3):
                    for b in range(3):
                        rot[jid, a, b] = 1.0 if a == b else 0.0
                rot[jid, i, i] = c
                rot[jid, j, j] = c
                rot[jid, j, i] = s
                rot[jid, i, j] = -s
            else:  # _rotate_columns(parent, axis, c, s)
                for a in range(3):
                    for b in range(3):
                        rot[jid, a, b] = rot[p, a, b]
                for a in range(3):
                    ci = rot[p, a, i]
                    cj = rot[p, a, j]
                    if axis == 1:
                        rot[jid, a, 0] = cj * c - ci * s
                        rot[jid, a, 2] = cj * s + ci * c
                    else:
                        rot[jid, a, i] = ci * c + cj * s
                        rot[jid, a, j] = cj * c - ci * s

    @njit(cache=True)
    def _hand_poses(
        q: FloatArray,
        parents: IntArray,
        axes: IntArray,
        trans: FloatArray,
        upto: int,
        joint: int,
        offset: FloatArray,
        hand: FloatArray,
        camera: FloatArray,
    ) -> None:
        """Hand-sphere centres (n, 3) and camera frames (n, 3, 3) of configurations (n, nq):
        ``BatchContacts.body_poses`` of the hand body (joint pose plus one offset, summed
        ``(r0 v0 + r1 v1) + r2 v2``) and the camera rotation (the same joint's)."""
        nj = parents.shape[0]
        rot = np.empty((nj + 1, 3, 3))
        pos = np.empty((nj + 1, 3))
        for r in range(q.shape[0]):
            _fk_row(q[r], parents, axes, trans, upto, rot, pos)
            for a in range(3):
                hand[r, a] = pos[joint, a] + (
                    (rot[joint, a, 0] * offset[0] + rot[joint, a, 1] * offset[1])
                    + rot[joint, a, 2] * offset[2]
                )
                for b in range(3):
                    camera[r, a, b] = rot[joint, a, b]

    @njit(cache=True)
    def _observe(
        hand: FloatArray,
        camera: FloatArray,
        target: FloatArray,
        scene: IntArray,
        offsets: FloatArray,
        dirs_z: FloatArray,
        floor: BoolArray,
        center: FloatArray,
        brot: FloatArray,
        half: FloatArray,
        parallel: BoolArray,
        safe_d: FloatArray,
        range_cm: float,
        cap_cm: float,
        offset_cm: FloatArray,
        sensors_cm: FloatArray,
    ) -> None:
        """The capped camera-frame target offset [cm] and the six sensors [cm] of each row."""
        nbox = center.shape[1]
        for r in range(hand.shape[0]):
            # camera_offsets_m: numpy's matmul of (1, 3) by a column-major 3x3.
            d0 = target[r, 0] - hand[r, 0]
            d1 = target[r, 1] - hand[r, 1]
            d2 = target[r, 2] - hand[r, 2]
            for k in range(3):
                m = _fma(d2, camera[r, 2, k], _fma(d0, camera[r, 0, k], d1 * camera[r, 1, k]))
                v = m * 100.0
                offset_cm[r, k] = min(max(v, -cap_cm), cap_cm)
            s = scene[r]
            for d in range(6):
                o0 = hand[r, 0] + offsets[d, 0]
                o1 = hand[r, 1] + offsets[d, 1]
                o2 = hand[r, 2] + offsets[d, 2]
                best = np.inf
                if floor[s]:
                    dz = dirs_z[d]
                    if o2 <= 0.0:
                        plane = 0.0
                    elif dz < 0.0:
                        plane = o2 / -dz
                    else:
                        plane = np.inf
                    best = min(best, plane)
                for j in range(nbox):
                    x0 = o0 - center[s, j, 0]
                    x1 = o1 - center[s, j, 1]
                    x2 = o2 - center[s, j, 2]
                    t_near = -np.inf
                    t_far = np.inf
                    outside = False
                    for c in range(3):
                        lo = _fma(
                            x2, brot[s, j, 2, c], _fma(x1, brot[s, j, 1, c], x0 * brot[s, j, 0, c])
                        )
                        h = half[s, j, c]
                        if parallel[s, j, d, c]:
                            t_lo = -np.inf
                            t_hi = np.inf
                            if abs(lo) > h:
                                outside = True
                        else:
                            sd = safe_d[s, j, d, c]
                            t1 = (-h - lo) / sd
                            t2 = (h - lo) / sd
                            t_lo = min(t1, t2)
                            t_hi = max(t1, t2)
                        t_near = max(t_near, t_lo) if c > 0 else t_lo
                        t_far = min(t_far, t_hi) if c > 0 else t_hi
                    if t_near <= t_far and t_far >= 0.0 and not outside:
                        best = min(best, max(t_near, 0.0))
                sensors_cm[r, d] = min(best * 100.0, range_cm)

    @njit(cache=True)
    def _move(
        q_from: FloatArray,
        dq: FloatArray,
        ctrl: IntArray,
        lower: FloatArray,
        upper: FloatArray,
        saturate: bool,
        parents: IntArray,
        axes: IntArray,
        trans: FloatArray,
        upto: int,
        joint: int,
        offset: FloatArray,
        scene: IntArray,
        floor: BoolArray,
        radius: float,
        center: FloatArray,
        brot: FloatArray,
        half: FloatArray,
        margin: float,
        q_to: FloatArray,
        hand: FloatArray,
        camera: FloatArray,
        code: IntArray,
        flags: BoolArray,
    ) -> None:
        """Apply each move, pose the arm there and check it (hand mode, end configuration)."""
        n, nq = q_from.shape
        nbox = center.shape[1]
        for r in range(n):
            for a in range(nq):
                q_to[r, a] = q_from[r, a]
            for k in range(ctrl.shape[0]):
                jnt = ctrl[k]
                v = q_to[r, jnt] + dq[r, k]
                if saturate:
                    v = min(max(v, lower[jnt]), upper[jnt])
                q_to[r, jnt] = v
        _hand_poses(q_to, parents, axes, trans, upto, joint, offset, hand, camera)
        for r in range(n):
            for j in range(nbox):
                flags[r, j] = False
            legal = True
            for a in range(nq):
                if not (q_to[r, a] >= lower[a] and q_to[r, a] <= upper[a]):
                    legal = False
            if not legal:
                code[r] = KERNEL_ILLEGAL
                continue
            s = scene[r]
            if floor[s] and hand[r, 2] - radius < 0.0:
                code[r] = KERNEL_ILLEGAL
                continue
            code[r] = KERNEL_ALLOWED
            for j in range(nbox):
                # Sphere against the oriented box: distance of the centre from the box.
                x0 = hand[r, 0] - center[s, j, 0]
                x1 = hand[r, 1] - center[s, j, 1]
                x2 = hand[r, 2] - center[s, j, 2]
                dist2 = 0.0
                for c in range(3):
                    lo = x0 * brot[s, j, 0, c] + x1 * brot[s, j, 1, c] + x2 * brot[s, j, 2, c]
                    e = abs(lo) - half[s, j, c]
                    if e > 0.0:
                        dist2 += e * e
                reach = radius + margin
                if dist2 <= reach * reach:
                    flags[r, j] = True
                    code[r] = KERNEL_CONFIRM


if HAVE_NUMBA:

    @njit(cache=True)
    def _row_norms(d: FloatArray, out: FloatArray) -> None:
        """``np.linalg.norm`` of each 3-vector row (its dot product, then the root)."""
        for r in range(d.shape[0]):
            x0, x1, x2 = d[r, 0], d[r, 1], d[r, 2]
            out[r] = math.sqrt(_fma(x2, x2, _fma(x1, x1, x0 * x0)))


def row_norms(d: FloatArray) -> FloatArray | None:
    """Per row of ``d`` (n, 3), ``float(np.linalg.norm(d[i]))`` bit for bit; ``None`` where
    the compiled version cannot promise that (no numba, or this numpy sums differently)."""
    if not HAVE_NUMBA or not _sums_match():
        return None
    out = np.empty(len(d))
    _row_norms(np.ascontiguousarray(d, dtype=np.float64), out)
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
        _hand_poses(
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
        _observe(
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
        _move(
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
    "HandKernel",
    "hand_kernel",
    "row_norms",
    "supported",
]
