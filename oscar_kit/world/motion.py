"""Whether each of a batch of moves is allowed: :meth:`oscar_kit.ReachTask.check_move`, batched.

Why: the serial rule is, per move, "illegal if the target configuration leaves the joint
limits; else walk the sub-steps (full-arm mode: no arm point moves more than
:data:`oscar_kit.task.SUBSTEP_M` between two; hand mode: only the end) and stop at the first
one in contact — illegal if something is below the floor there, else a collision". Walking
every sub-step of every move is most of the cost of a full-arm rollout, although almost all
moves pass far from everything. :class:`MoveChecker` first bounds the motion of the whole move:
a point of body *b* moves at most ``δ_b = Σ_j ρ_jb |Δq_j|`` (``ρ_jb`` bounds the distance of any
point of *b* from the axis of joint *j*, by the triangle inequality along the chain, as the
task's own lever arms), and two bodies move relative to each other at most by the same sum over
the joints between them. So the first half of the sub-steps lies within ``δ / 2`` of the start
pose and the second half within ``δ / 2`` of the end pose, which the rollout knows anyway: two
broad-phase tests with inflated shapes rule out most moves entirely. Only the halves and pairs
they cannot rule out are searched, as intervals of sub-steps tested at their centres and split
down to single sub-steps — the very configurations the serial loop checks, with its sub-step
count and interpolation — which the exact tests of
:class:`~oscar_kit.world.contacts.BatchContacts` settle, earliest sub-step first. The bounds
are exact arithmetic; the broad-phase margin (1 mm) covers rounding and python-fcl's tolerance.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from oscar_kit.reach.rules import CODE_COLLISION, CODE_ILLEGAL, JointLimitRule
from oscar_kit.world.arrays import all_rows, any_rows, some
from oscar_kit.world.contacts import FLOOR_SLACK_M, BatchContacts, BodyPoses

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

#: Code of an allowed move (refusals use the outcome codes of :mod:`oscar_kit.reach.rules`).
ALLOWED = -1
#: Largest displacement of any arm point between two full-arm checks [m].
SUBSTEP_M = 0.01


def apply_moves(
    q: FloatArray,
    dq: FloatArray,
    controlled: IntArray,
    lower: FloatArray,
    upper: FloatArray,
    joint_limits: JointLimitRule,
) -> FloatArray:
    """The configurations moves ask for: ``q`` (n, nq) with the controlled joints stepped by
    ``dq`` (n, controlled) [rad], each joint stopped at its limit (``lower``/``upper`` of the
    controlled joints) under the ``"saturate"`` rule. Under ``"end"`` a step past a limit is
    kept, and :meth:`MoveChecker.check` refuses it as illegal."""
    q_to = q.copy()
    q_to[:, controlled] += dq
    if joint_limits == "saturate":
        q_to[:, controlled] = np.clip(q_to[:, controlled], lower, upper)
    return q_to


def lever_arm_bounds(contacts: BatchContacts, *, tight: bool = True) -> FloatArray:
    """``ρ[j, b]`` [m]: bound on the distance of any point of body *b* from controlled joint *j*.

    By the triangle inequality along the chain: the joint offsets from joint *j* down to the
    body's joint, plus the shape centre's offset in that joint's frame, plus the shape's
    bounding radius; 0 when joint *j* does not move the body. With ``tight``, the first offset,
    fixed in joint *j*'s own frame, counts only with its part across the axis (the shoulder's
    0.25 m above the base yaw axis adds nothing to a distance from that axis): the broad
    phase's bound. Without, every offset counts whole: the looser bound whose maximum over the
    bodies fixes a full-arm move's sub-step count (:meth:`MoveChecker.substeps`), as the
    sub-step rule was first stated.
    """
    robot = contacts.robot
    model = robot.model
    checker = contacts.checkers[0]
    rho = np.zeros((len(robot.controlled), contacts.n_bodies))
    for k, j in enumerate(robot.controlled):
        joint_id = j + 1  # pinocchio joint ids start after the universe
        for b, body in enumerate(checker.bodies):
            frame = model.frames[robot.frame_id(body.link)]
            chain = []
            jid = frame.parentJoint
            while jid > joint_id:
                chain.append(jid)
                jid = model.parents[jid]
            if jid != joint_id:
                continue  # the body is not moved by this joint
            centre = np.asarray((frame.placement * body.local).translation)
            if not tight:
                offsets = sum(
                    float(np.linalg.norm(model.jointPlacements[c].translation)) for c in chain
                )
                rho[k, b] = offsets + float(np.linalg.norm(centre)) + body.radius
                continue
            axis = contacts.kin.axis_local(joint_id)
            if chain:
                first = np.asarray(model.jointPlacements[chain[-1]].translation)
                offsets = _across(first, axis) + sum(
                    float(np.linalg.norm(model.jointPlacements[c].translation)) for c in chain[:-1]
                )
                rho[k, b] = offsets + float(np.linalg.norm(centre)) + body.radius
            else:
                rho[k, b] = _across(centre, axis) + body.radius
    return rho


def body_lever_arms(contacts: BatchContacts) -> FloatArray:
    """The broad phase's lever arms: :func:`lever_arm_bounds` with ``tight=True``."""
    return lever_arm_bounds(contacts, tight=True)


def _across(v: FloatArray, axis: FloatArray) -> float:
    """Length of the part of ``v`` perpendicular to the unit vector ``axis``."""
    return float(np.linalg.norm(v - (v @ axis) * axis))


class MoveChecker:
    """Whether moves are allowed, for a batch of moves in one mode.

    The rule: a move is *illegal* if its end configuration leaves the joint limits; else its
    sub-steps are checked in order (hand mode: the end configuration only; full-arm mode:
    :meth:`substeps` of them, so that no arm point moves more than :data:`SUBSTEP_M` between
    two) and the first one in contact decides: illegal if a body is below the floor there,
    else a collision.

    Args:
        contacts: Batched contact queries for the mode.
    """

    def __init__(self, contacts: BatchContacts) -> None:
        self.contacts = contacts
        self.robot = contacts.robot
        self.mode = contacts.mode
        self.controlled = np.array(self.robot.controlled, dtype=np.int64)
        lever = None if self.mode == "hand" else lever_arm_bounds(contacts, tight=False).max(axis=1)
        #: Per controlled joint, the bound [m] the sub-step count uses (``None`` in hand mode).
        self.lever_arms_m: FloatArray | None = lever
        self.lever: FloatArray | None = None if lever is None else lever[:, None]
        self.rho = body_lever_arms(contacts)  # (controlled, bodies)
        moves = self.rho > 0.0
        pairs = contacts.self_pairs
        # Relative motion of a pair: only joints that move exactly one of the two bodies.
        self.rho_pair = np.zeros((len(self.controlled), len(pairs)))
        for p, (i, j) in enumerate(pairs):
            only_i = moves[:, i] & ~moves[:, j]
            only_j = moves[:, j] & ~moves[:, i]
            self.rho_pair[:, p] = np.where(only_i, self.rho[:, i], 0.0) + np.where(
                only_j, self.rho[:, j], 0.0
            )
        self.lower, self.upper = self.robot.lower, self.robot.upper

    def within_limits(self, q: FloatArray) -> BoolArray:
        """Per row, whether every joint is within its limits (inclusive)."""
        return all_rows((q >= self.lower) & (q <= self.upper))

    def substeps(self, q_from: FloatArray, q_to: FloatArray) -> IntArray:
        """Sub-step count of each move: ``ceil(Σ_j bound_j |Δq_j| / SUBSTEP_M)``, at least 1
        (1 in hand mode)."""
        if self.lever is None:
            return np.ones(len(q_from), dtype=np.int64)
        dq = q_to[:, self.controlled] - q_from[:, self.controlled]
        # A stack of (1, 3) @ (3, 1) products is the same dot product as the serial 1-D one.
        travel = np.matmul(np.abs(dq)[:, None, :], self.lever)[:, 0, 0]
        return np.array([max(1, math.ceil(float(t) / SUBSTEP_M)) for t in travel], np.int64)

    def refused_configuration(self, q_from: FloatArray, q_to: FloatArray, scene: int) -> FloatArray:
        """The configuration at which a refused move ``q_from -> q_to`` (nq,) fails: ``q_to``
        if it leaves the joint limits, else the first sub-step in contact (the sub-steps as
        :meth:`check` walks them)."""
        if not self.within_limits(q_to[None, :])[0]:
            return q_to.copy()
        n = int(self.substeps(q_from[None, :], q_to[None, :])[0])
        cfg = np.array(
            [q_to if i == n else q_from + (q_to - q_from) * (i / n) for i in range(1, n + 1)]
        )
        floor, touch = self.contacts.contacts(cfg, np.full(n, scene, dtype=np.int64))
        hit = np.flatnonzero(floor | touch)
        return cfg[int(hit[0])] if len(hit) else q_to.copy()

    def pairs_to_check(self, poses_start: BodyPoses) -> IntArray:
        """Self pairs a batch of trials needs checked, from the poses at their starts.

        A pair with no controlled joint between its bodies (the wrist links, whose joints stay
        put) keeps its relative pose for a whole trial; if no trial starts with such a pair
        within the broad-phase margin, the pair can never touch and is left out.
        """
        rigid = np.flatnonzero(~self.rho_pair.any(axis=0))
        moving = np.flatnonzero(self.rho_pair.any(axis=0))
        if len(rigid) and self.contacts.self_near(poses_start, 0.0, rigid).any():
            return np.arange(len(self.contacts.self_pairs))
        return moving

    def check(
        self,
        q_from: FloatArray,
        q_to: FloatArray,
        poses_from: BodyPoses | None,
        poses_to: BodyPoses,
        scene: IntArray,
        pairs: IntArray | None = None,
    ) -> IntArray:
        """Outcome code of each move: :data:`ALLOWED`, ``CODE_ILLEGAL`` or ``CODE_COLLISION``.

        Args:
            q_from: Current configurations (n, nq) [rad], all legal and free.
            q_to: Proposed configurations (n, nq) [rad].
            poses_from: Body poses at ``q_from`` (needed in full-arm mode).
            poses_to: Body poses at ``q_to``.
            scene: Scene index per row.
            pairs: Self pairs to check (:meth:`pairs_to_check`; all if omitted).
        """
        n = len(q_from)
        code = np.full(n, ALLOWED, dtype=np.int64)
        legal = self.within_limits(q_to)
        code[~legal] = CODE_ILLEGAL
        rows = np.flatnonzero(legal)
        if not len(rows):
            return code
        m = len(rows)
        sc = scene[rows]
        if self.lever is None or poses_from is None:
            code[rows] = self._end_only(poses_to.take(rows), sc)
            return code
        adq = np.abs(q_to[rows][:, self.controlled] - q_from[rows][:, self.controlled])
        delta = adq @ self.rho
        half_pair = 0.5 * (adq @ self.rho_pair)
        # Sub-steps in the first half of a move are within delta / 2 of its start, the others
        # within delta / 2 of its end: test each half from the pose at its end of the move
        # (both halves in one pass).
        both = _stack_poses(poses_from.take(rows), poses_to.take(rows))
        halves = self._flags(
            both,
            np.concatenate([sc, sc]),
            np.concatenate([0.5 * delta, 0.5 * delta]),
            np.concatenate([half_pair, half_pair]),
            pairs,
        )
        flagged = halves.any_flag()
        keep = np.flatnonzero(flagged[:m] | flagged[m:])
        if not len(keep):
            return code
        start, end = halves.take(keep), halves.take(keep + m)
        sub_rows = rows[keep]
        nsub = self.substeps(q_from[sub_rows], q_to[sub_rows])
        first = start.with_range(np.ones(len(keep), np.int64), nsub // 2)
        second = end.with_range(nsub // 2 + 1, nsub)
        todo = _Intervals.concatenate([first, second])
        todo = todo.take(np.flatnonzero((todo.lo <= todo.hi) & todo.any_flag()))
        code[sub_rows] = self._walk(
            q_from[sub_rows],
            q_to[sub_rows],
            poses_to.take(sub_rows),
            scene[sub_rows],
            nsub,
            todo,
        )
        return code

    def _end_only(self, poses: BodyPoses, scene: IntArray) -> IntArray:
        """Codes of moves checked at their end configuration only (hand mode, one sub-step)."""
        c = self.contacts
        below = any_rows((c.lowest_z(poses) < 0.0) & c.floor[scene][:, None])
        out = np.where(below, CODE_ILLEGAL, ALLOWED)
        rows, bodies, boxes = np.nonzero(c.obstacle_near(poses, scene) & ~below[:, None, None])
        for row, body, box in zip(rows.tolist(), bodies.tolist(), boxes.tolist(), strict=True):
            if out[row] == ALLOWED and c.confirm_obstacle(poses, row, body, box, int(scene[row])):
                out[row] = CODE_COLLISION
        pair_rows, pairs = np.nonzero(c.self_near(poses) & ~below[:, None])
        for row, pair in zip(pair_rows.tolist(), pairs.tolist(), strict=True):
            if out[row] == ALLOWED and c.confirm_self(poses, row, pair, int(scene[row])):
                out[row] = CODE_COLLISION
        return out.astype(np.int64)

    def _flags(
        self,
        poses: BodyPoses,
        scene: IntArray,
        inflate: FloatArray,
        inflate_pair: FloatArray,
        pairs: IntArray | None,
    ) -> _Intervals:
        """What may touch within ``inflate`` of ``poses`` (one interval per row, range unset)."""
        c = self.contacts
        m = len(scene)
        floor = (c.lowest_z(poses) - inflate < FLOOR_SLACK_M) & c.floor[scene][:, None]
        obstacle = c.obstacle_near(poses, scene, inflate)
        pair = c.self_near(poses, inflate_pair, pairs)
        zero = np.zeros(m, dtype=np.int64)
        return _Intervals(np.arange(m), zero, zero, floor, obstacle, pair)

    def _walk(
        self,
        qf: FloatArray,
        qt: FloatArray,
        poses_to: BodyPoses,
        sc: IntArray,
        nsub: IntArray,
        todo: _Intervals,
    ) -> IntArray:
        """Codes of moves ``qf -> qt`` from their sub-steps ``1..nsub`` (the last is ``qt``,
        whose body poses ``poses_to`` are known).

        The sub-steps are searched as intervals: an interval of sub-steps is tested once, at
        its centre, with every shape inflated by the farthest any of its sub-steps can be from
        there; an interval that cannot be ruled out is split in :data:`BRANCHING` parts, down
        to single sub-steps, which are tested exactly. What each interval still has to test
        (floor per body, obstacle per body and box, self pair) narrows as it is split.
        """
        c = self.contacts
        m = len(qf)
        adq = np.abs(qt[:, self.controlled] - qf[:, self.controlled])
        delta, delta_pair = adq @ self.rho, adq @ self.rho_pair
        big = np.iinfo(np.int64).max
        first_floor = np.full(m, big, dtype=np.int64)
        found: list[_Found] = []
        todo = _split(todo)
        while len(todo.arm):
            todo = todo.take(np.flatnonzero(todo.lo < first_floor[todo.arm]))
            if not len(todo.arm):
                break
            arm, lo, hi = todo.arm, todo.lo, todo.hi
            n_a = nsub[arm]
            single = lo == hi
            end = single & (lo == n_a)
            # Exact sub-step configurations as the serial loop computes them; interval centres.
            frac = np.where(single, lo / n_a, (lo + hi) / (2.0 * n_a))
            mid = np.flatnonzero(~end)
            cfg = qf[arm[mid]] + (qt[arm[mid]] - qf[arm[mid]]) * frac[mid, None]
            poses = _merge(poses_to, arm, end, mid, c.body_poses(cfg) if len(mid) else None)
            spread = np.where(single, 0.0, (hi - lo) / (2.0 * n_a))
            infl = delta[arm] * spread[:, None]
            # Floor: exact for single sub-steps, with the interval's spread otherwise.
            low = c.lowest_z(poses)
            floor = todo.floor & np.where(single[:, None], low < 0.0, low - infl < FLOOR_SLACK_M)
            hit = single & any_rows(floor)
            np.minimum.at(first_floor, arm[hit], lo[hit])
            ii, bb, kk = np.nonzero(todo.obstacle)
            near = c.obstacle_pairs_near(
                poses.translation[ii, bb],
                poses.half_axis[ii, bb],
                c.capsule_radius[bb] + infl[ii, bb],
                sc[arm[ii]],
                kk,
            )
            obstacle = np.zeros(todo.obstacle.shape, dtype=bool)
            obstacle[ii[near], bb[near], kk[near]] = True
            cand = near & single[ii]
            if some(cand):
                ci, cb, ck = ii[cand], bb[cand], kk[cand]
                found.append(
                    _Found(arm[ci], lo[ci], 0, cb, ck, poses.rotation[ci], poses.translation[ci])
                )
            pair = np.zeros(todo.pair.shape, dtype=bool)
            ii, pp = np.nonzero(todo.pair)
            if len(ii):
                near = c.self_pairs_near(poses, ii, pp, delta_pair[arm[ii], pp] * spread[ii])
                pair[ii[near], pp[near]] = True
                cand = near & single[ii]
                if some(cand):
                    ci, cp = ii[cand], pp[cand]
                    found.append(
                        _Found(
                            arm[ci],
                            lo[ci],
                            1,
                            cp,
                            np.full(len(ci), -1, np.int64),
                            poses.rotation[ci],
                            poses.translation[ci],
                        )
                    )
            todo = _Intervals(arm, lo, hi, floor, obstacle, pair)
            todo = _split(todo.take(np.flatnonzero(~single & todo.any_flag())))
        first_touch = self._confirm(found, first_floor, sc)
        out = np.full(m, ALLOWED, dtype=np.int64)
        out[first_floor < big] = CODE_ILLEGAL
        out[first_touch < first_floor] = CODE_COLLISION
        return out

    def _confirm(self, found: list[_Found], first_floor: IntArray, scene: IntArray) -> IntArray:
        """Earliest sub-step of each move with a contact python-fcl confirms (before the floor).

        Candidates are tried per move in sub-step order; a move's later candidates are skipped
        once one is confirmed, and candidates at or after its first floor contact never count.
        """
        c = self.contacts
        big = np.iinfo(np.int64).max
        first = np.full(len(first_floor), big, dtype=np.int64)
        if not found:
            return first
        arm = np.concatenate([f.arm for f in found])
        sub = np.concatenate([f.sub for f in found])
        part = np.concatenate([np.full(len(f.arm), i) for i, f in enumerate(found)])
        item = np.concatenate([np.arange(len(f.arm)) for f in found])
        live = sub < first_floor[arm]
        order = np.flatnonzero(live)[np.lexsort((sub[live], arm[live]))]
        if not len(order):
            return first
        arms = arm[order]
        cuts = [0, *(np.flatnonzero(arms[1:] != arms[:-1]) + 1).tolist(), len(order)]
        for begin, stop in itertools.pairwise(cuts):
            a = int(arms[begin])
            sc = int(scene[a])
            for o in order[begin:stop]:
                f, i = found[int(part[o])], int(item[o])
                rot, pos = f.rotation[i], f.translation[i]
                if f.kind == 0:
                    body = int(f.index[i])
                    obstacle = int(c.boxes.index[sc, int(f.box[i])])
                    touching = c.checkers[sc].body_touches_obstacle(
                        body, obstacle, rot[body], pos[body]
                    )
                else:
                    p = int(f.index[i])
                    i_body, j_body = c.self_pairs[p]
                    touching = c.checkers[sc].bodies_touch(
                        p, rot[i_body], pos[i_body], rot[j_body], pos[j_body]
                    )
                if touching:  # the earliest contact of this move: the rest cannot matter
                    first[a] = int(sub[o])
                    break
        return first


@dataclass(frozen=True)
class _Found:
    """Pairs at single sub-steps that the broad phase kept, with the bodies' poses there."""

    arm: IntArray
    sub: IntArray
    kind: int  # 0: (body, box); 1: self pair
    index: IntArray  # body (kind 0) or self pair (kind 1)
    box: IntArray
    rotation: FloatArray  # (m, bodies, 3, 3)
    translation: FloatArray  # (m, bodies, 3)


@dataclass(frozen=True)
class _Intervals:
    """Intervals ``lo..hi`` of sub-steps of moves ``arm`` and what they still have to test."""

    arm: IntArray
    lo: IntArray
    hi: IntArray
    floor: BoolArray  # (I, bodies)
    obstacle: BoolArray  # (I, bodies, boxes)
    pair: BoolArray  # (I, self pairs)

    def take(self, idx: IntArray) -> _Intervals:
        return _Intervals(
            self.arm[idx],
            self.lo[idx],
            self.hi[idx],
            self.floor[idx],
            self.obstacle[idx],
            self.pair[idx],
        )

    def with_range(self, lo: IntArray, hi: IntArray) -> _Intervals:
        """The same tests over ``lo..hi``, one interval per move ``0..len - 1``."""
        arm = np.arange(len(lo))
        return _Intervals(arm, lo, hi, self.floor, self.obstacle, self.pair)

    def any_flag(self) -> BoolArray:
        return any_rows(self.floor) | any_rows(self.obstacle) | any_rows(self.pair)

    @staticmethod
    def concatenate(parts: list[_Intervals]) -> _Intervals:
        return _Intervals(
            *(
                np.concatenate([getattr(p, f) for p in parts])
                for f in ("arm", "lo", "hi", "floor", "obstacle", "pair")
            )
        )


def _stack_poses(a: BodyPoses, b: BodyPoses) -> BodyPoses:
    """The rows of ``a`` then those of ``b`` (body poses only)."""
    return BodyPoses(
        np.concatenate([a.rotation, b.rotation]),
        np.concatenate([a.translation, b.translation]),
        np.concatenate([a.half_axis, b.half_axis]),
    )


def _merge(
    poses_to: BodyPoses, arm: IntArray, end: BoolArray, mid: IntArray, computed: BodyPoses | None
) -> BodyPoses:
    """Poses of a level's intervals: the known end poses, and the computed ones at ``mid``."""
    if computed is None:
        return poses_to.take(arm)
    if not some(end):
        return computed
    last = np.flatnonzero(end)
    fields = []
    for name in ("rotation", "translation", "half_axis"):
        have, new = getattr(poses_to, name), getattr(computed, name)
        out = np.empty((len(arm), *new.shape[1:]))
        out[mid] = new
        out[last] = have[arm[last]]
        fields.append(out)
    return BodyPoses(*fields)


#: Parts an undecided interval of sub-steps is split into.
BRANCHING = 4
#: Intervals of at most this many sub-steps are split into single sub-steps.
SINGLES = 6


def _split(todo: _Intervals) -> _Intervals:
    """Split each interval in :data:`BRANCHING` parts, or in single sub-steps when it has at
    most :data:`SINGLES` of them."""
    lo, hi = todo.lo, todo.hi
    length = hi - lo + 1
    parts = np.where(length <= SINGLES, length, BRANCHING)[:, None]
    k = np.arange(max(BRANCHING, SINGLES))
    start = lo[:, None] + (k * length[:, None]) // parts
    stop = lo[:, None] + ((k + 1) * length[:, None]) // parts - 1
    stop = np.where(k < parts, stop, start - 1)
    ok = start <= stop
    parent = np.nonzero(ok)[0]
    return _Intervals(
        todo.arm[parent],
        start[ok],
        stop[ok],
        todo.floor[parent],
        todo.obstacle[parent],
        todo.pair[parent],
    )


__all__ = ["ALLOWED", "MoveChecker", "body_lever_arms"]
