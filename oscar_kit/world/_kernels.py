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

from oscar_kit.world.compiled import (
    KERNEL_ALLOWED,
    KERNEL_CONFIRM,
    KERNEL_ILLEGAL,
    RUN_COLLISION,
    RUN_ILLEGAL,
    RUN_MAX_MOVES,
    RUN_MOVE,
    RUN_NONFINITE,
    RUN_STOPPED,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
#: :data:`oscar_kit.controller.DEAD_BAND`, written out here so that numba's on-disk cache of
#: the fused loop, which tracks this file, cannot hold another value (a test keeps them equal).
dead_band = 1e-9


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


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
def _hand_pose_row(
    q: FloatArray,
    parents: IntArray,
    axes: IntArray,
    trans: FloatArray,
    upto: int,
    joint: int,
    offset: FloatArray,
    rot: FloatArray,
    pos: FloatArray,
    hand: FloatArray,
    camera: FloatArray,
) -> None:
    """The hand-sphere centre (3,) and camera frame (3, 3) of one configuration (scratch
    ``rot``, ``pos``): ``BatchContacts.body_poses`` of the hand body (joint pose plus one
    offset, summed ``(r0 v0 + r1 v1) + r2 v2``) and the camera rotation (the same joint's)."""
    _fk_row(q, parents, axes, trans, upto, rot, pos)
    for a in range(3):
        hand[a] = pos[joint, a] + (
            (rot[joint, a, 0] * offset[0] + rot[joint, a, 1] * offset[1])
            + rot[joint, a, 2] * offset[2]
        )
        for b in range(3):
            camera[a, b] = rot[joint, a, b]


@njit(cache=True, error_model="numpy")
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
    """Hand-sphere centres (n, 3) and camera frames (n, 3, 3) of configurations (n, nq)."""
    nj = parents.shape[0]
    rot = np.empty((nj + 1, 3, 3))
    pos = np.empty((nj + 1, 3))
    for r in range(q.shape[0]):
        _hand_pose_row(
            q[r], parents, axes, trans, upto, joint, offset, rot, pos, hand[r], camera[r]
        )


@njit(cache=True, error_model="numpy")
def _offset_row(
    hand: FloatArray,
    camera: FloatArray,
    target: FloatArray,
    cap_cm: float,
    cap_direction: bool,
    offset_cm: FloatArray,
) -> None:
    """One arm's target offset in the camera frame [cm] (3,) (``camera_offsets_m``: numpy's
    matmul of (1, 3) by a column-major 3x3), each component capped to ``±cap_cm``, or with
    ``cap_direction`` scaled as a whole so that its largest component is ``±cap_cm``
    (``capped_offsets_cm``)."""
    d0 = target[0] - hand[0]
    d1 = target[1] - hand[1]
    d2 = target[2] - hand[2]
    big = 0.0
    for k in range(3):
        m = _fma(d2, camera[2, k], _fma(d0, camera[0, k], d1 * camera[1, k]))
        v = m * 100.0
        offset_cm[k] = v if cap_direction else min(max(v, -cap_cm), cap_cm)
        big = max(big, abs(v))
    if cap_direction and big > cap_cm:
        for k in range(3):
            offset_cm[k] = offset_cm[k] * (cap_cm / big)


@njit(cache=True, error_model="numpy")
def _observe_row(
    hand: FloatArray,
    camera: FloatArray,
    target: FloatArray,
    s: int,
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
    cap_direction: bool,
    offset_cm: FloatArray,
    sensors_cm: FloatArray,
) -> None:
    """One arm's capped camera-frame target offset [cm] (3,) and six sensors [cm] (6,)."""
    nbox = center.shape[1]
    _offset_row(hand, camera, target, cap_cm, cap_direction, offset_cm)
    for d in range(6):
        o0 = hand[0] + offsets[d, 0]
        o1 = hand[1] + offsets[d, 1]
        o2 = hand[2] + offsets[d, 2]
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
                lo = _fma(x2, brot[s, j, 2, c], _fma(x1, brot[s, j, 1, c], x0 * brot[s, j, 0, c]))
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
        sensors_cm[d] = min(best * 100.0, range_cm)


@njit(cache=True, error_model="numpy")
def _observe_turned_row(
    hand: FloatArray,
    camera: FloatArray,
    target: FloatArray,
    s: int,
    dirs: FloatArray,
    radius: float,
    floor: BoolArray,
    center: FloatArray,
    brot: FloatArray,
    half: FloatArray,
    range_cm: float,
    cap_cm: float,
    cap_direction: bool,
    offset_cm: FloatArray,
    sensors_cm: FloatArray,
) -> None:
    """:func:`_observe_row` with the six rays ``dirs`` (6, 3) in the hand's frame, which is the
    camera frame ``camera``: they turn with the hand (``paper_camera``). As
    :class:`~oscar_kit.world.layout.LayoutSensors` reads a body-frame site on the hand: the
    world direction as its ``einsum`` sums it, ``(r0 d0 + r2 d2) + r1 d1``; the ray from the
    sphere's surface, ``hand + radius * direction`` [m]; the floor a plane; each box a slab test
    with the origin and direction in its frame as its ``matmul`` sums them (fused multiply-adds
    in index order), an axis parallel where ``|direction| < 1e-15``."""
    nbox = center.shape[1]
    _offset_row(hand, camera, target, cap_cm, cap_direction, offset_cm)
    for d in range(6):
        e0, e1, e2 = dirs[d, 0], dirs[d, 1], dirs[d, 2]
        w0 = (camera[0, 0] * e0 + camera[0, 2] * e2) + camera[0, 1] * e1
        w1 = (camera[1, 0] * e0 + camera[1, 2] * e2) + camera[1, 1] * e1
        w2 = (camera[2, 0] * e0 + camera[2, 2] * e2) + camera[2, 1] * e1
        o0 = hand[0] + radius * w0
        o1 = hand[1] + radius * w1
        o2 = hand[2] + radius * w2
        best = np.inf
        if floor[s]:
            if o2 <= 0.0:
                plane = 0.0
            elif w2 < 0.0:
                plane = o2 / -w2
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
                b0, b1, b2 = brot[s, j, 0, c], brot[s, j, 1, c], brot[s, j, 2, c]
                lo = _fma(x2, b2, _fma(x1, b1, x0 * b0))
                ld = _fma(w2, b2, _fma(w1, b1, w0 * b0))
                h = half[s, j, c]
                if abs(ld) < 1e-15:
                    t_lo = -np.inf
                    t_hi = np.inf
                    if abs(lo) > h:
                        outside = True
                else:
                    t1 = (-h - lo) / ld
                    t2 = (h - lo) / ld
                    t_lo = min(t1, t2)
                    t_hi = max(t1, t2)
                t_near = max(t_near, t_lo) if c > 0 else t_lo
                t_far = min(t_far, t_hi) if c > 0 else t_hi
            if t_near <= t_far and t_far >= 0.0 and not outside:
                best = min(best, max(t_near, 0.0))
        sensors_cm[d] = min(best * 100.0, range_cm)


@njit(cache=True, error_model="numpy")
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
    cap_direction: bool,
    body_frame: bool,
    dirs: FloatArray,
    radius: float,
    offset_cm: FloatArray,
    sensors_cm: FloatArray,
) -> None:
    """The capped camera-frame target offset [cm] and the six sensors [cm] of each row: along
    world axes (:func:`_observe_row`), or with ``body_frame`` along ``dirs`` in the hand's
    frame (:func:`_observe_turned_row`, rays from a sphere of ``radius`` [m])."""
    for r in range(hand.shape[0]):
        if body_frame:
            _observe_turned_row(
                hand[r],
                camera[r],
                target[r],
                scene[r],
                dirs,
                radius,
                floor,
                center,
                brot,
                half,
                range_cm,
                cap_cm,
                cap_direction,
                offset_cm[r],
                sensors_cm[r],
            )
            continue
        _observe_row(
            hand[r],
            camera[r],
            target[r],
            scene[r],
            offsets,
            dirs_z,
            floor,
            center,
            brot,
            half,
            parallel,
            safe_d,
            range_cm,
            cap_cm,
            cap_direction,
            offset_cm[r],
            sensors_cm[r],
        )


@njit(cache=True, error_model="numpy")
def _apply_row(
    q_from: FloatArray,
    dq: FloatArray,
    ctrl: IntArray,
    lower: FloatArray,
    upper: FloatArray,
    saturate: bool,
    q_to: FloatArray,
) -> None:
    """``apply_moves`` for one configuration."""
    for a in range(q_from.shape[0]):
        q_to[a] = q_from[a]
    for k in range(ctrl.shape[0]):
        jnt = ctrl[k]
        v = q_to[jnt] + dq[k]
        if saturate:
            v = min(max(v, lower[jnt]), upper[jnt])
        q_to[jnt] = v


@njit(cache=True, error_model="numpy")
def _check_row(
    q_to: FloatArray,
    hand: FloatArray,
    s: int,
    lower: FloatArray,
    upper: FloatArray,
    floor: BoolArray,
    radius: float,
    center: FloatArray,
    brot: FloatArray,
    half: FloatArray,
    margin: float,
    flags: BoolArray,
) -> int:
    """The kernel code of one end configuration (hand mode); ``flags`` marks the boxes for
    python-fcl."""
    nbox = center.shape[1]
    for j in range(nbox):
        flags[j] = False
    for a in range(q_to.shape[0]):
        if not (q_to[a] >= lower[a] and q_to[a] <= upper[a]):
            return KERNEL_ILLEGAL
    if floor[s] and hand[2] - radius < 0.0:
        return KERNEL_ILLEGAL
    code = KERNEL_ALLOWED
    for j in range(nbox):
        # Sphere against the oriented box: distance of the centre from the box.
        x0 = hand[0] - center[s, j, 0]
        x1 = hand[1] - center[s, j, 1]
        x2 = hand[2] - center[s, j, 2]
        dist2 = 0.0
        for c in range(3):
            lo = x0 * brot[s, j, 0, c] + x1 * brot[s, j, 1, c] + x2 * brot[s, j, 2, c]
            e = abs(lo) - half[s, j, c]
            if e > 0.0:
                dist2 += e * e
        reach = radius + margin
        if dist2 <= reach * reach:
            flags[j] = True
            code = KERNEL_CONFIRM
    return code


@njit(cache=True, error_model="numpy")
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
    nj = parents.shape[0]
    rot = np.empty((nj + 1, 3, 3))
    pos = np.empty((nj + 1, 3))
    for r in range(q_from.shape[0]):
        _apply_row(q_from[r], dq[r], ctrl, lower, upper, saturate, q_to[r])
        _hand_pose_row(
            q_to[r], parents, axes, trans, upto, joint, offset, rot, pos, hand[r], camera[r]
        )
        code[r] = _check_row(
            q_to[r],
            hand[r],
            scene[r],
            lower,
            upper,
            floor,
            radius,
            center,
            brot,
            half,
            margin,
            flags[r],
        )


@njit(cache=True, error_model="numpy")
def _sphere_hits_boxes(
    hand: FloatArray,
    s: int,
    radius: float,
    center: FloatArray,
    brot: FloatArray,
    half: FloatArray,
    flags: BoolArray,
) -> bool:
    """Whether the hand sphere touches one of the flagged boxes: the closed-form test (the
    centre's squared distance from the box at most the radius squared), as python-fcl's
    sphere-box test decides it."""
    for j in range(center.shape[1]):
        if not flags[j]:
            continue
        x0 = hand[0] - center[s, j, 0]
        x1 = hand[1] - center[s, j, 1]
        x2 = hand[2] - center[s, j, 2]
        dist2 = 0.0
        for c in range(3):
            lo = x0 * brot[s, j, 0, c] + x1 * brot[s, j, 1, c] + x2 * brot[s, j, 2, c]
            e = abs(lo) - half[s, j, c]
            if e > 0.0:
                dist2 += e * e
        if dist2 <= radius * radius:
            return True
    return False


@njit(cache=True, error_model="numpy")
def _sigmoid(x: float) -> float:
    """:func:`oscar_kit.network.sigmoid`, ``0.5 (1 + tanh(x / 2))``, with the ``tanh`` taken
    as ``1 - 2 / (exp(x) + 1)`` (a third of the cost of the C library's ``tanh``). Equal to it
    to a few units in the last place, and like it exactly 0 or 1 where ``tanh`` rounds to
    ±1: a saturated hidden unit contributes exactly nothing or its whole weight, as in numpy
    (the plain ``1 / (1 + exp(-x))`` would leave ~1e-18 there, enough to turn an override
    sum of exactly zero positive)."""
    t = 1.0 - 2.0 / (math.exp(x) + 1.0)
    return 0.5 * (1.0 + t)


@njit(cache=True, error_model="numpy")
def _decide_row(
    w1: FloatArray,
    w2: FloatArray,
    x: FloatArray,
    hid: FloatArray,
    out: FloatArray,
    nc: int,
    step_rad: float,
    full_step_at: float,
    dq: FloatArray,
) -> int:
    """One network's forward pass on inputs ``x`` and the action rule of ``decode_actions``:
    the outputs into ``out`` (7,) (``hid`` is scratch), the joint steps [rad] into ``dq``
    (nc,); returns :data:`RUN_MOVE`, :data:`RUN_STOPPED` (the override is on) or
    :data:`RUN_NONFINITE`. Shared by the fused hand loop and the full-arm lock-step loop.

    Each unit sums its inputs in input order, and the logistic is :func:`_sigmoid`: equal to
    :func:`oscar_kit.network.forward` (an ``einsum`` and numpy's SIMD ``tanh``) to a few units
    in the last place, not bit for bit.
    """
    n_hid, n_in = w1.shape
    n_out = w2.shape[0]
    # The units' sums are independent, so the loops run across units (they pipeline) with
    # the order within a unit kept.
    for h in range(n_hid):
        hid[h] = w1[h, 0] * x[0]
    for i in range(1, n_in):
        for h in range(n_hid):
            hid[h] = hid[h] + w1[h, i] * x[i]
    for h in range(n_hid):
        hid[h] = _sigmoid(hid[h])
    for o in range(n_out):
        out[o] = w2[o, 0] * hid[0]
    for h in range(1, n_hid):
        for o in range(n_out):
            out[o] = out[o] + w2[o, h] * hid[h]
    for k in range(nc):
        out[2 * k + 1] = _sigmoid(out[2 * k + 1])
    for o in range(n_out):
        if not math.isfinite(out[o]):
            return RUN_NONFINITE
    if out[n_out - 1] > dead_band:
        return RUN_STOPPED
    for k in range(nc):
        d = out[2 * k]
        sign = 1.0 if d > dead_band else (-1.0 if d < -dead_band else 0.0)
        dq[k] = sign * min(min(max(out[2 * k + 1], 0.0), 1.0) / full_step_at, 1.0) * step_rad
    return RUN_MOVE


@njit(cache=True, error_model="numpy")
def _run_networks(
    q: FloatArray,
    hand: FloatArray,
    camera: FloatArray,
    moves: IntArray,
    status: IntArray,
    q_next: FloatArray,
    hand_next: FloatArray,
    camera_next: FloatArray,
    flags: BoolArray,
    outputs: FloatArray,
    target: FloatArray,
    scene: IntArray,
    w_in: FloatArray,
    w_out: FloatArray,
    step_rad: float,
    full_step_at: float,
    max_moves: int,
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
    floor: BoolArray,
    radius: float,
    center: FloatArray,
    brot: FloatArray,
    half: FloatArray,
    margin: float,
    s_offsets: FloatArray,
    dirs_z: FloatArray,
    s_floor: BoolArray,
    s_center: FloatArray,
    s_rot: FloatArray,
    s_half: FloatArray,
    parallel: BoolArray,
    safe_d: FloatArray,
    range_cm: float,
    cap_cm: float,
    cap_direction: bool,
    proximity: bool,
    body_frame: bool,
    s_dirs: FloatArray,
    s_radius: float,
    joint_inputs: bool,
    bias: float,
    noisy: bool,
    noise_cm: FloatArray,
    missed: BoolArray,
    noise_when_clear: bool,
) -> None:
    """Run trials ``todo`` to their ends with their networks; ``status`` gets each end.

    Per trial and move: observe (the sensors along world axes, or with ``body_frame`` along
    ``s_dirs`` in the hand's frame from a sphere of ``s_radius`` [m]; if ``noisy``, trial
    ``t``'s distances after ``m`` moves get ``noise_cm[t, m]``, clipped to [0, range], and
    read the range where ``missed[t, m]``, and a clear distance (the range) stays clear
    unless ``noise_when_clear``, as ``TrialNoise.apply`` does; read as ``range_cm``
    minus their distance if ``proximity``, the layout reading of ``SensorLayout.encode``; then the
    controlled joints' angles [rad] if ``joint_inputs``; the last input is ``bias`` unless it
    is NaN), the
    network's forward pass (inputs summed in order), the action rule of ``decode_actions``,
    the move and its check, with the sphere-box contact decided in closed form.
    """
    nj = parents.shape[0]
    rot = np.empty((nj + 1, 3, 3))
    pos = np.empty((nj + 1, 3))
    n_in = w_in.shape[2]
    n_hid = w_in.shape[1]
    nc = ctrl.shape[0]
    x = np.empty(n_in)
    hid = np.empty(n_hid)
    dq = np.empty(nc)
    x_offset = x[0:3]
    x_sensors = x[3:9]
    if not np.isnan(bias):
        x[n_in - 1] = bias
    for t in range(q.shape[0]):
        if moves[t] >= max_moves:
            status[t] = RUN_MAX_MOVES
            continue
        # Views of the trial's rows, made once per trial.
        out = outputs[t]
        q_t, q_n = q[t], q_next[t]
        hand_t, hand_n = hand[t], hand_next[t]
        camera_t, camera_n = camera[t], camera_next[t]
        target_t, flags_t, s = target[t], flags[t], scene[t]
        w1, w2 = w_in[t], w_out[t]
        while True:
            if body_frame:
                _observe_turned_row(
                    hand_t,
                    camera_t,
                    target_t,
                    s,
                    s_dirs,
                    s_radius,
                    s_floor,
                    s_center,
                    s_rot,
                    s_half,
                    range_cm,
                    cap_cm,
                    cap_direction,
                    x_offset,
                    x_sensors,
                )
            else:
                _observe_row(
                    hand_t,
                    camera_t,
                    target_t,
                    s,
                    s_offsets,
                    dirs_z,
                    s_floor,
                    s_center,
                    s_rot,
                    s_half,
                    parallel,
                    safe_d,
                    range_cm,
                    cap_cm,
                    cap_direction,
                    x_offset,
                    x_sensors,
                )
            if noisy:
                m = moves[t]
                for d in range(6):
                    if missed[t, m, d]:
                        x_sensors[d] = range_cm
                    elif noise_when_clear or x_sensors[d] < range_cm:
                        x_sensors[d] = min(max(x_sensors[d] + noise_cm[t, m, d], 0.0), range_cm)
            if proximity:
                for d in range(6):
                    x_sensors[d] = range_cm - x_sensors[d]
            if joint_inputs:
                for k in range(nc):
                    x[9 + k] = q_t[ctrl[k]]
            decided = _decide_row(w1, w2, x, hid, out, nc, step_rad, full_step_at, dq)
            if decided != RUN_MOVE:
                status[t] = decided
                break
            _apply_row(q_t, dq, ctrl, lower, upper, saturate, q_n)
            _hand_pose_row(
                q_n, parents, axes, trans, upto, joint, offset, rot, pos, hand_n, camera_n
            )
            code = _check_row(
                q_n, hand_n, s, lower, upper, floor, radius, center, brot, half, margin, flags_t
            )
            if code == KERNEL_ILLEGAL:
                status[t] = RUN_ILLEGAL
                break
            if code == KERNEL_CONFIRM and _sphere_hits_boxes(
                hand_n, s, radius, center, brot, half, flags_t
            ):
                status[t] = RUN_COLLISION
                break
            for a in range(q_t.shape[0]):
                q_t[a] = q_n[a]
            for a in range(3):
                hand_t[a] = hand_n[a]
                for b in range(3):
                    camera_t[a, b] = camera_n[a, b]
            moves[t] += 1
            if moves[t] >= max_moves:
                status[t] = RUN_MAX_MOVES
                break


@njit(cache=True, error_model="numpy")
def _observe_decide(
    rows: IntArray,
    hand: FloatArray,
    camera: FloatArray,
    target: FloatArray,
    scene: IntArray,
    w_in: FloatArray,
    w_out: FloatArray,
    step_rad: float,
    full_step_at: float,
    nc: int,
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
    cap_direction: bool,
    outputs: FloatArray,
    dq: FloatArray,
    status: IntArray,
) -> None:
    """One lock-step decision of each running trial (the paper's sensors): row ``r`` is trial
    ``rows[r]`` of the batch (its target, scene and network), at hand ``hand[r]`` and camera
    frame ``camera[r]``. Observe as :func:`_observe_row`, then :func:`_decide_row`: the
    outputs (m, 7), the joint steps (m, nc) [rad] and ``RUN_MOVE`` / ``RUN_STOPPED`` /
    ``RUN_NONFINITE`` (m,)."""
    x = np.empty(w_in.shape[2])
    hid = np.empty(w_in.shape[1])
    x_offset = x[0:3]
    x_sensors = x[3:9]
    for r in range(hand.shape[0]):
        t = rows[r]
        _observe_row(
            hand[r],
            camera[r],
            target[t],
            scene[t],
            offsets,
            dirs_z,
            floor,
            center,
            brot,
            half,
            parallel,
            safe_d,
            range_cm,
            cap_cm,
            cap_direction,
            x_offset,
            x_sensors,
        )
        status[r] = _decide_row(
            w_in[t], w_out[t], x, hid, outputs[r], nc, step_rad, full_step_at, dq[r]
        )


@njit(cache=True, error_model="numpy")
def _decide(
    rows: IntArray,
    x: FloatArray,
    w_in: FloatArray,
    w_out: FloatArray,
    step_rad: float,
    full_step_at: float,
    nc: int,
    outputs: FloatArray,
    dq: FloatArray,
    status: IntArray,
) -> None:
    """:func:`_decide_row` of each running trial on its inputs ``x[r]`` (any number), row ``r``
    being trial ``rows[r]``'s network."""
    hid = np.empty(w_in.shape[1])
    for r in range(x.shape[0]):
        t = rows[r]
        status[r] = _decide_row(
            w_in[t], w_out[t], x[r], hid, outputs[r], nc, step_rad, full_step_at, dq[r]
        )


@njit(cache=True, error_model="numpy")
def _row_norms(d: FloatArray, out: FloatArray, fused: bool) -> None:
    """``np.linalg.norm`` of each 3-vector row (its dot product, then the root), summed
    with fused multiply-adds or with plain products and sums, as this machine's BLAS does."""
    for r in range(d.shape[0]):
        x0, x1, x2 = d[r, 0], d[r, 1], d[r, 2]
        if fused:
            out[r] = math.sqrt(_fma(x2, x2, _fma(x1, x1, x0 * x0)))
        else:
            out[r] = math.sqrt((x0 * x0 + x1 * x1) + x2 * x2)
