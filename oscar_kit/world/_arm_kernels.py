"""The numba functions of the compiled full-arm move (:class:`oscar_kit.world.compiled.ArmKernel`).

Imported only when a compiled move is first used (as :mod:`oscar_kit.world._kernels`, whose
kinematics, joint update and ``fma`` they share); compiled once and then loaded from numba's
on-disk cache.

The walk is the one of :meth:`oscar_kit.world.motion.MoveChecker.check`: the two halves of a
move's sub-steps are tested against the start and the end pose with every shape inflated by
half its bound on the move's displacement; what they cannot rule out is searched as intervals
of sub-steps tested at their centres, split in ``branching`` parts down to single sub-steps,
each interval testing only what its parent could not rule out. Here the search is depth first,
earliest sub-step first, so a move's walk stops at its first sub-step below the floor.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from oscar_kit.world._kernels import _apply_row, _fk_row, _fma
from oscar_kit.world.compiled import (
    KERNEL_ALLOWED,
    KERNEL_CONFIRM,
    KERNEL_FALLBACK,
    KERNEL_ILLEGAL,
    SHAPE_SPHERE,
)
from oscar_kit.world.geometry import _TINY

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


#: ``chain``: (joint parents, joint axes, joint translations, body joints, body offsets, body
#: half lengths); ``shapes``: (kind, shape radius, shape half length, bounding radius, capsule
#: radius, self-pair first body, self-pair second body) per body or pair; ``boxes``: (centres,
#: rotations, half extents, bounding radii) per scene and box.
Chain = tuple[IntArray, IntArray, FloatArray, IntArray, FloatArray, FloatArray]
Shapes = tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray, IntArray, IntArray]
Boxes = tuple[FloatArray, FloatArray, FloatArray, FloatArray]


@njit(cache=True, error_model="numpy", inline="always")
def _arm_pose_row(
    q: FloatArray,
    chain: Chain,
    upto: int,
    rot: FloatArray,
    pos: FloatArray,
    b_rot: FloatArray,
    b_pos: FloatArray,
    b_half: FloatArray,
) -> None:
    """Every body's pose at one configuration (scratch ``rot``, ``pos``), as
    ``BatchContacts.body_poses`` composes them: the body's joint pose plus one offset, summed
    ``(r0 v0 + r1 v1) + r2 v2``, and the half axis ``r[:, 2] * half_length``."""
    parents, axes, trans, body_joint, body_offset, half_length = chain
    _fk_row(q, parents, axes, trans, upto, rot, pos)
    for b in range(body_joint.shape[0]):
        j = body_joint[b]
        for a in range(3):
            b_pos[b, a] = pos[j, a] + (
                (rot[j, a, 0] * body_offset[b, 0] + rot[j, a, 1] * body_offset[b, 1])
                + rot[j, a, 2] * body_offset[b, 2]
            )
            for c in range(3):
                b_rot[b, a, c] = rot[j, a, c]
            b_half[b, a] = rot[j, a, 2] * half_length[b]


@njit(cache=True, error_model="numpy")
def _arm_poses(
    q: FloatArray,
    chain: Chain,
    upto: int,
    hand_body: int,
    cam_joint: int,
    hand: FloatArray,
    camera: FloatArray,
) -> None:
    """Hand-sphere centres (n, 3) and camera frames (n, 3, 3) of configurations (n, nq)."""
    nj, nb = chain[0].shape[0], chain[3].shape[0]
    rot, pos = np.empty((nj + 1, 3, 3)), np.empty((nj + 1, 3))
    b_rot, b_pos, b_half = np.empty((nb, 3, 3)), np.empty((nb, 3)), np.empty((nb, 3))
    for r in range(q.shape[0]):
        _arm_pose_row(q[r], chain, upto, rot, pos, b_rot, b_pos, b_half)
        for a in range(3):
            hand[r, a] = b_pos[hand_body, a]
            for c in range(3):
                camera[r, a, c] = rot[cam_joint, a, c]


@njit(cache=True, error_model="numpy", inline="always")
def _lowest_z(b: int, b_rot: FloatArray, b_pos: FloatArray, shapes: Shapes) -> float:
    """Height of body ``b``'s lowest point [m], as ``BatchContacts.lowest_z``."""
    kind, shape_r, shape_half = shapes[0], shapes[1], shapes[2]
    if kind[b] == SHAPE_SPHERE:
        return b_pos[b, 2] - shape_r[b]
    axis_z = abs(b_rot[b, 2, 2])
    radial = math.sqrt(max(0.0, 1.0 - axis_z * axis_z))
    return b_pos[b, 2] - shape_half[b] * axis_z - shape_r[b] * radial


@njit(cache=True, error_model="numpy", inline="always")
def _near_box(
    p: FloatArray, h_axis: FloatArray, bound_r: float, cap_r: float, boxes: Boxes, s: int, k: int
) -> bool:
    """Whether the broad phase keeps a capsule (centre ``p``, half axis ``h_axis``, radii with
    the inflation and the margin) and box ``k`` of scene ``s``: ``BatchContacts.obstacle_near``'s
    bounding spheres, then the separating axes of ``geometry.capsule_box_separated``."""
    center, brot, half = boxes[0][s, k], boxes[1][s, k], boxes[2][s, k]
    g0, g1, g2 = p[0] - center[0], p[1] - center[1], p[2] - center[2]
    reach = bound_r + boxes[3][s, k]
    if not g0 * g0 + g1 * g1 + g2 * g2 <= reach * reach:
        return False
    m0 = g0 * brot[0, 0] + g1 * brot[1, 0] + g2 * brot[2, 0]
    m1 = g0 * brot[0, 1] + g1 * brot[1, 1] + g2 * brot[2, 1]
    m2 = g0 * brot[0, 2] + g1 * brot[1, 2] + g2 * brot[2, 2]
    hx = h_axis[0] * brot[0, 0] + h_axis[1] * brot[1, 0] + h_axis[2] * brot[2, 0]
    hy = h_axis[0] * brot[0, 1] + h_axis[1] * brot[1, 1] + h_axis[2] * brot[2, 1]
    hz = h_axis[0] * brot[0, 2] + h_axis[1] * brot[1, 2] + h_axis[2] * brot[2, 2]
    ax, ay, az = abs(hx), abs(hy), abs(hz)
    ex, ey, ez = half[0], half[1], half[2]
    r = cap_r
    if abs(m0) > ax + ex + r or abs(m1) > ay + ey + r or abs(m2) > az + ez + r:
        return False
    # Axes h x e_k: the capsule axis projects to a point, the sphere to r |h x e_k|.
    if abs(hz * m1 - hy * m2) > ey * az + ez * ay + r * math.sqrt(hy * hy + hz * hz):
        return False
    if abs(hx * m2 - hz * m0) > ex * az + ez * ax + r * math.sqrt(hx * hx + hz * hz):
        return False
    return not abs(hy * m0 - hx * m1) > ex * ay + ey * ax + r * math.sqrt(hx * hx + hy * hy)


@njit(cache=True, error_model="numpy", inline="always")
def _clip01(x: float) -> float:
    return min(max(x, 0.0), 1.0)


@njit(cache=True, error_model="numpy", inline="always")
def _segment_distance(ca: FloatArray, ha: FloatArray, cb: FloatArray, hb: FloatArray) -> float:
    """``geometry.segment_distance`` of one pair of segments (centre and half vector each)."""
    p1x, p1y, p1z = ca[0] - ha[0], ca[1] - ha[1], ca[2] - ha[2]
    d1x, d1y, d1z = 2.0 * ha[0], 2.0 * ha[1], 2.0 * ha[2]
    p2x, p2y, p2z = cb[0] - hb[0], cb[1] - hb[1], cb[2] - hb[2]
    d2x, d2y, d2z = 2.0 * hb[0], 2.0 * hb[1], 2.0 * hb[2]
    rx, ry, rz = p1x - p2x, p1y - p2y, p1z - p2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    c = d1x * rx + d1y * ry + d1z * rz
    b = d1x * d2x + d1y * d2y + d1z * d2z
    has_a, has_e = a > _TINY, e > _TINY
    safe_a = a if has_a else 1.0
    safe_e = e if has_e else 1.0
    denom = a * e - b * b
    s = _clip01((b * f - c * e) / denom) if denom > 0.0 else 0.0
    t = (b * s + f) / safe_e
    if t < 0.0:
        s = -c / safe_a
    elif t > 1.0:
        s = (b - c) / safe_a
    t = _clip01(t)
    # A point for the second segment: t = 0 and s from the first; for the first: s = 0.
    if not has_e:
        s = -c / safe_a
    if not has_a:
        t = _clip01(f / safe_e)
    s = _clip01(s) if has_a else 0.0
    if not has_e:
        t = 0.0
    gx = (p1x + s * d1x) - (p2x + t * d2x)
    gy = (p1y + s * d1y) - (p2y + t * d2y)
    gz = (p1z + s * d1z) - (p2z + t * d2z)
    return math.sqrt(gx * gx + gy * gy + gz * gz)


@njit(cache=True, error_model="numpy", inline="always")
def _near_pair(p: int, b_pos: FloatArray, b_half: FloatArray, shapes: Shapes, slack: float) -> bool:
    """Whether the broad phase keeps self pair ``p`` (``BatchContacts.self_pairs_near``:
    bounding spheres, then the capsules' axis distance), with ``slack`` added (inflation plus
    margin)."""
    bound_r, cap_r = shapes[3], shapes[4]
    a, b = shapes[5][p], shapes[6][p]
    g0 = b_pos[a, 0] - b_pos[b, 0]
    g1 = b_pos[a, 1] - b_pos[b, 1]
    g2 = b_pos[a, 2] - b_pos[b, 2]
    reach = bound_r[a] + bound_r[b] + slack
    if not g0 * g0 + g1 * g1 + g2 * g2 <= reach * reach:
        return False
    d = _segment_distance(b_pos[a], b_half[a], b_pos[b], b_half[b])
    return d <= cap_r[a] + cap_r[b] + slack


@njit(cache=True, error_model="numpy", inline="always")
def _flag(
    s: int,
    b_rot: FloatArray,
    b_pos: FloatArray,
    b_half: FloatArray,
    scale: float,
    delta: FloatArray,
    dpair: FloatArray,
    flags_in: BoolArray,
    flags_out: BoolArray,
    shapes: Shapes,
    boxes: Boxes,
    margin: float,
    slack: float,
) -> bool:
    """What of ``flags_in`` may touch anywhere within ``scale`` times the displacement bounds
    ``delta`` (bodies) and ``dpair`` (pairs) of the poses, into ``flags_out``; whether anything
    may. The flags: the floor per body, then (body, box), then the self pairs."""
    nb, nbox, npair = delta.shape[0], boxes[0].shape[1], dpair.shape[0]
    bound_r, cap_r = shapes[3], shapes[4]
    found = False
    for b in range(nb):
        out = False
        if flags_in[b]:
            out = _lowest_z(b, b_rot, b_pos, shapes) - delta[b] * scale < slack
        flags_out[b] = out
        found = found or out
    for b in range(nb):
        infl = delta[b] * scale + margin
        for k in range(nbox):
            i = nb + b * nbox + k
            out = False
            if flags_in[i]:
                out = _near_box(
                    b_pos[b], b_half[b], bound_r[b] + infl, cap_r[b] + infl, boxes, s, k
                )
            flags_out[i] = out
            found = found or out
    base = nb + nb * nbox
    for p in range(npair):
        out = False
        if flags_in[base + p]:
            out = _near_pair(p, b_pos, b_half, shapes, dpair[p] * scale + margin)
        flags_out[base + p] = out
        found = found or out
    return found


@njit(cache=True, error_model="numpy", inline="always")
def _put(row: IntArray, kind: int, index: int, box: int) -> None:
    row[0], row[1], row[2] = kind, index, box


@njit(cache=True, error_model="numpy", inline="always")
def _single(
    s: int,
    b_rot: FloatArray,
    b_pos: FloatArray,
    b_half: FloatArray,
    flags_in: BoolArray,
    shapes: Shapes,
    boxes: Boxes,
    margin: float,
    found: IntArray,
) -> int:
    """The exact tests of one sub-step: -1 if a flagged body is below the floor; else the
    number of pairs the broad phase keeps (within the margin), written to ``found`` as
    ``(kind 0 (body, box) or 1 (self pair), body or pair, box or -1)``."""
    nb, nbox, npair = shapes[0].shape[0], boxes[0].shape[1], shapes[5].shape[0]
    bound_r, cap_r = shapes[3], shapes[4]
    for b in range(nb):
        if flags_in[b] and _lowest_z(b, b_rot, b_pos, shapes) < 0.0:
            return -1
    n = 0
    for b in range(nb):
        for k in range(nbox):
            if flags_in[nb + b * nbox + k] and _near_box(
                b_pos[b], b_half[b], bound_r[b] + margin, cap_r[b] + margin, boxes, s, k
            ):
                _put(found[n], 0, b, k)
                n += 1
    base = nb + nb * nbox
    for p in range(npair):
        if flags_in[base + p] and _near_pair(p, b_pos, b_half, shapes, margin):
            _put(found[n], 1, p, -1)
            n += 1
    return n


@njit(cache=True, error_model="numpy", inline="always")
def _push_split(
    lo: int,
    hi: int,
    flags: BoolArray,
    branching: int,
    singles: int,
    st_lo: IntArray,
    st_hi: IntArray,
    st_flags: BoolArray,
    top: int,
) -> int:
    """Push the parts of ``lo..hi`` (``motion._split``: ``branching`` parts, or single
    sub-steps when it has at most ``singles``), last part first, each with ``flags``; the new
    stack top, or -1 if the stack is full."""
    length = hi - lo + 1
    parts = length if length <= singles else branching
    for k in range(parts - 1, -1, -1):
        start = lo + (k * length) // parts
        stop = lo + ((k + 1) * length) // parts - 1
        if start > stop:
            continue
        if top >= st_lo.shape[0]:
            return -1
        st_lo[top], st_hi[top] = start, stop
        st_flags[top, :] = flags
        top += 1
    return top


@njit(cache=True, error_model="numpy")
def _arm_move(
    q_from: FloatArray,
    dq: FloatArray,
    scene: IntArray,
    start: IntArray,
    pair_on: BoolArray,
    saturate: bool,
    ctrl: IntArray,
    lower: FloatArray,
    upper: FloatArray,
    chain: Chain,
    upto: int,
    hand_body: int,
    cam_joint: int,
    shapes: Shapes,
    floor_checked: BoolArray,
    boxes: Boxes,
    b_valid: BoolArray,
    floor: BoolArray,
    lever: FloatArray,
    rho: FloatArray,
    rho_pair: FloatArray,
    consts: tuple[float, float, float, int, int, int, bool],
    q_to: FloatArray,
    hand: FloatArray,
    camera: FloatArray,
    code: IntArray,
    nsub: IntArray,
    at: IntArray,
    ncand: IntArray,
    cand: IntArray,
    cand_rot: FloatArray,
    cand_pos: FloatArray,
) -> None:
    """Apply each move, pose the arm there and walk its sub-steps from ``start`` on (full-arm
    mode), earliest first, to the first that decides or needs python-fcl.

    ``consts`` is (broad-phase margin, floor slack, sub-step length [m], branching, singles,
    stack depth, whether numpy's travel product fuses its multiply-adds).
    ``code`` gets :data:`KERNEL_ALLOWED`; :data:`KERNEL_ILLEGAL` (the limits, or
    sub-step ``at[r]`` is below the floor); :data:`KERNEL_CONFIRM`: at sub-step ``at[r]`` the
    broad phase keeps the pairs ``cand[r, :ncand[r]]``, with the bodies' poses there in
    ``cand_rot[r]``, ``cand_pos[r]`` (if python-fcl confirms none, walk on from ``at[r] + 1``);
    or :data:`KERNEL_FALLBACK`: the interval stack is too small, the numpy walk decides.
    """
    margin, slack, substep_m, branching, singles, depth, fused = consts
    nj, nb, nbox = chain[0].shape[0], chain[3].shape[0], boxes[0].shape[1]
    npair, nc, nq = rho_pair.shape[1], ctrl.shape[0], q_from.shape[1]
    nf = nb + nb * nbox + npair
    rot, pos = np.empty((nj + 1, 3, 3)), np.empty((nj + 1, 3))
    f_rot, f_pos, f_half = np.empty((nb, 3, 3)), np.empty((nb, 3)), np.empty((nb, 3))
    t_rot, t_pos, t_half = np.empty((nb, 3, 3)), np.empty((nb, 3)), np.empty((nb, 3))
    c_rot, c_pos, c_half = np.empty((nb, 3, 3)), np.empty((nb, 3)), np.empty((nb, 3))
    cfg, adq = np.empty(nq), np.empty(nc)
    delta, dpair = np.empty(nb), np.empty(npair)
    all_on = np.empty(nf, dtype=np.bool_)
    first = np.empty(nf, dtype=np.bool_)
    second = np.empty(nf, dtype=np.bool_)
    child = np.empty(nf, dtype=np.bool_)
    st_lo, st_hi = np.empty(depth, dtype=np.int64), np.empty(depth, dtype=np.int64)
    st_flags = np.empty((depth, nf), dtype=np.bool_)
    for r in range(q_from.shape[0]):
        qf, qt, s, begin = q_from[r], q_to[r], scene[r], start[r]
        ncand[r] = 0
        at[r] = 0
        _apply_row(qf, dq[r], ctrl, lower, upper, saturate, qt)
        _arm_pose_row(qt, chain, upto, rot, pos, t_rot, t_pos, t_half)
        for a in range(3):
            hand[r, a] = t_pos[hand_body, a]
            for c in range(3):
                camera[r, a, c] = rot[cam_joint, a, c]
        nsub[r] = 1
        legal = True
        for a in range(nq):
            if not (qt[a] >= lower[a] and qt[a] <= upper[a]):
                legal = False
        if not legal:
            code[r] = KERNEL_ILLEGAL
            continue
        # ``MoveChecker.substeps``: numpy's (1, nc) @ (nc, 1) product sums in index order,
        # with fused multiply-adds or plain ones as this machine's BLAS does (checked when the
        # kernel is made).
        for k in range(nc):
            adq[k] = abs(qt[ctrl[k]] - qf[ctrl[k]])
        travel = adq[0] * lever[0]
        for k in range(1, nc):
            travel = _fma(adq[k], lever[k], travel) if fused else travel + adq[k] * lever[k]
        n = max(1, math.ceil(travel / substep_m))
        nsub[r] = n
        # Displacement bounds of the bodies and pairs over the whole move.
        for b in range(nb):
            acc = 0.0
            for k in range(nc):
                acc += adq[k] * rho[k, b]
            delta[b] = acc
        for p in range(npair):
            acc = 0.0
            for k in range(nc):
                acc += adq[k] * rho_pair[k, p]
            dpair[p] = acc
        for b in range(nb):
            all_on[b] = floor[s] and floor_checked[b]
            for k in range(nbox):
                all_on[nb + b * nbox + k] = b_valid[s, k]
        for p in range(npair):
            all_on[nb + nb * nbox + p] = pair_on[p]
        # The two halves, tested from the poses at their ends of the move; the first half's
        # parts end on top of the stack.
        half_n = n // 2
        top = 0
        if _flag(
            s,
            t_rot,
            t_pos,
            t_half,
            0.5,
            delta,
            dpair,
            all_on,
            second,
            shapes,
            boxes,
            margin,
            slack,
        ):
            top = _push_split(half_n + 1, n, second, branching, singles, st_lo, st_hi, st_flags, 0)
        if begin <= half_n and top >= 0:
            _arm_pose_row(qf, chain, upto, rot, pos, f_rot, f_pos, f_half)
            if _flag(
                s,
                f_rot,
                f_pos,
                f_half,
                0.5,
                delta,
                dpair,
                all_on,
                first,
                shapes,
                boxes,
                margin,
                slack,
            ):
                top = _push_split(1, half_n, first, branching, singles, st_lo, st_hi, st_flags, top)
        result = KERNEL_ALLOWED if top >= 0 else KERNEL_FALLBACK
        while top > 0:
            top -= 1
            lo, hi = st_lo[top], st_hi[top]
            if hi < begin:  # walked by an earlier call
                continue
            flags = st_flags[top]
            single = lo == hi
            if single and lo == n:
                p_rot, p_pos, p_half = t_rot, t_pos, t_half
            else:
                # The sub-step configurations as the numpy walk computes them; centres.
                frac = lo / n if single else (lo + hi) / (2.0 * n)
                for a in range(nq):
                    cfg[a] = qf[a] + (qt[a] - qf[a]) * frac
                _arm_pose_row(cfg, chain, upto, rot, pos, c_rot, c_pos, c_half)
                p_rot, p_pos, p_half = c_rot, c_pos, c_half
            if single:
                got = _single(s, p_rot, p_pos, p_half, flags, shapes, boxes, margin, cand[r])
                if got == 0:
                    continue
                at[r] = lo
                if got < 0:  # below the floor: later sub-steps cannot matter
                    result = KERNEL_ILLEGAL
                    break
                ncand[r] = got
                cand_rot[r, :, :, :] = p_rot
                cand_pos[r, :, :] = p_pos
                result = KERNEL_CONFIRM
                break
            spread = (hi - lo) / (2.0 * n)
            if _flag(
                s,
                p_rot,
                p_pos,
                p_half,
                spread,
                delta,
                dpair,
                flags,
                child,
                shapes,
                boxes,
                margin,
                slack,
            ):
                top = _push_split(lo, hi, child, branching, singles, st_lo, st_hi, st_flags, top)
                if top < 0:
                    result = KERNEL_FALLBACK
                    break
        code[r] = result


@njit(cache=True, error_model="numpy")
def _layout_read(
    q: FloatArray,
    scene: IntArray,
    chain: Chain,
    upto: int,
    s_body: IntArray,
    s_along: FloatArray,
    s_radius: FloatArray,
    s_dirs: FloatArray,
    s_in_body: BoolArray,
    floor: BoolArray,
    center: FloatArray,
    brot: FloatArray,
    half: FloatArray,
    valid: BoolArray,
    range_cm: float,
    out: FloatArray,
) -> None:
    """A sensor layout's noise-free readings [cm] (n, S) at configurations ``q`` (n, nq), as
    :meth:`LayoutSensors.read_cm <oscar_kit.world.layout.LayoutSensors.read_cm>` reads them
    from ``BatchContacts.body_poses`` (box obstacles and the floor; no meshes): each ray
    starts on its body's surface, the floor is a plane, a box a slab test in its frame.

    The operations are numpy's in its order: the body-frame directions as its ``einsum``
    sums them, ``(r0 d0 + r2 d2) + r1 d1``; the box-frame origin and direction as its
    ``matmul``, fused multiply-adds in index order (both checked at first use,
    ``compiled.layout_reader``).
    """
    nj, nb = chain[0].shape[0], chain[3].shape[0]
    rot, pos = np.empty((nj + 1, 3, 3)), np.empty((nj + 1, 3))
    b_rot, b_pos, b_half = np.empty((nb, 3, 3)), np.empty((nb, 3)), np.empty((nb, 3))
    nbox = center.shape[1]
    o = np.empty(3)
    d = np.empty(3)
    for r in range(q.shape[0]):
        s = scene[r]
        _arm_pose_row(q[r], chain, upto, rot, pos, b_rot, b_pos, b_half)
        for k in range(s_body.shape[0]):
            b = s_body[k]
            for a in range(3):
                if s_in_body[k]:
                    d[a] = (b_rot[b, a, 0] * s_dirs[k, 0] + b_rot[b, a, 2] * s_dirs[k, 2]) + (
                        b_rot[b, a, 1] * s_dirs[k, 1]
                    )
                else:
                    d[a] = s_dirs[k, a]
                point = b_pos[b, a] + s_along[k] * b_half[b, a]
                o[a] = point + s_radius[k] * d[a]
            best = np.inf
            if floor[s]:
                if o[2] <= 0.0:
                    plane = 0.0
                elif d[2] < 0.0:
                    plane = o[2] / -d[2]
                else:
                    plane = np.inf
                best = min(best, plane)
            for j in range(nbox):
                if not valid[s, j]:
                    continue
                x0 = o[0] - center[s, j, 0]
                x1 = o[1] - center[s, j, 1]
                x2 = o[2] - center[s, j, 2]
                t_near = -np.inf
                t_far = np.inf
                outside = False
                for c in range(3):
                    lo = _fma(
                        x2, brot[s, j, 2, c], _fma(x1, brot[s, j, 1, c], x0 * brot[s, j, 0, c])
                    )
                    ld = _fma(
                        d[2],
                        brot[s, j, 2, c],
                        _fma(d[1], brot[s, j, 1, c], d[0] * brot[s, j, 0, c]),
                    )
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
            out[r, k] = min(best * 100.0, range_cm)
