"""The numba functions of the compiled hand-mode move (:mod:`oscar_kit.world.compiled`).

Imported only when a compiled move is first used, so that importing :mod:`oscar_kit` does not
import numba; compiled once and then loaded from numba's on-disk cache.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from oscar_kit.world.compiled import KERNEL_ALLOWED, KERNEL_CONFIRM, KERNEL_ILLEGAL

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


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


@njit(cache=True)
def _row_norms(d: FloatArray, out: FloatArray) -> None:
    """``np.linalg.norm`` of each 3-vector row (its dot product, then the root)."""
    for r in range(d.shape[0]):
        x0, x1, x2 = d[r, 0], d[r, 1], d[r, 2]
        out[r] = math.sqrt(_fma(x2, x2, _fma(x1, x1, x0 * x0)))
