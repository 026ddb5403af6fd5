"""Random legal starts for a batch of trials, each in its own scene (design §5).

A start is a configuration of joints 1-3 (the others at 0) drawn uniformly over the joint
ranges, joint 1 within ±90°, that passes every test of :meth:`oscar_kit.ReachTask.sample_start`:
the hand lies in the reach space of the targets (height, radius, the 180° sector), keeps the
obstacle margin (hand radius + 2 cm) from every obstacle, and the whole arm is free (no link in
an obstacle, below the floor or in another link, whatever the task's collision mode).

:func:`draw_starts` draws :data:`START_BLOCK` candidates at a time per generator (the same
values, in the same order, as one-at-a-time draws) and runs the exact tests in rounds, one
candidate per generator per round and all generators of a round as one batch, with the world's
batched kinematics and contacts; the first candidate of a generator that passes is its start.
So the starts equal one-at-a-time sampling bit for bit, but every generator is advanced by whole
blocks: use fresh generators (as the protocol and the evolution runs do).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument
from oscar_kit.targets import in_reach_space, maybe_in_reach_space
from oscar_kit.world.model import World

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

#: Start and target keep this distance from every obstacle: hand radius + 2 cm [m].
OBSTACLE_MARGIN_M = 0.07
#: Largest start angle of joint 1 [rad]: starts lie in the reach space, as the targets.
START_JOINT1_RAD = math.radians(90.0)
#: Candidates drawn at a time per generator.
START_BLOCK = 16


def starts_ok(world: World, q: FloatArray, hand: FloatArray, scene: IntArray) -> BoolArray:
    """Whether each candidate (n, nq), with its hand (n, 3) [m] in scene ``scene[i]``, is a
    legal start: in the reach space, clear of the obstacle margin, and free for the whole arm."""
    ok = np.array([in_reach_space(h) for h in hand], dtype=bool)
    for k in np.unique(scene).tolist():
        rows = np.flatnonzero(ok & (scene == k))
        obstacles = world.scenes[k].obstacles
        if len(rows) and obstacles:
            gap = np.min([o.distance(hand[rows], OBSTACLE_MARGIN_M) for o in obstacles], axis=0)
            ok[rows[gap < OBSTACLE_MARGIN_M]] = False
    rows = np.flatnonzero(ok)
    if len(rows):
        floor, touch = world.contacts("full_arm").contacts(q[rows], scene[rows])
        ok[rows[floor | touch]] = False
    return ok


def draw_starts(
    world: World,
    scene: IntArray,
    rngs: Sequence[np.random.Generator],
    low: FloatArray,
    high: FloatArray,
    max_tries: int = 100_000,
) -> FloatArray:
    """For each generator, its start in scene ``scene[i]`` of ``world``; shape (n, nq).

    Args:
        world: The arm and the scenes.
        scene: Scene index of each generator's trial.
        rngs: One fresh generator per trial.
        low: Lower bounds of the controlled joints' draws [rad].
        high: Upper bounds [rad].
        max_tries: Candidates per generator before giving up.

    Raises:
        InvalidArgument: A generator found no legal start in ``max_tries`` draws.
    """
    robot = world.robot
    controlled = list(robot.controlled)
    n_ctrl = len(controlled)
    scene = np.asarray(scene, dtype=np.int64)
    starts = np.zeros((len(rngs), robot.nq))
    pending = list(range(len(rngs)))
    tries = 0
    while pending:
        if tries >= max_tries:
            where = world.scenes[int(scene[pending[0]])]
            raise InvalidArgument(f"no legal start found in {max_tries} draws for {where!r}")
        block = min(START_BLOCK, max_tries - tries)
        q = np.zeros((len(pending) * block, robot.nq))
        draws = [rngs[i].uniform(low, high, size=(block, n_ctrl)) for i in pending]
        q[:, controlled] = np.concatenate(draws)
        hand = world.kinematics.hand_position(q)
        maybe = maybe_in_reach_space(hand).reshape(len(pending), block)
        where_of = np.repeat(scene[pending], block)
        # Each generator's candidates that pass the screen, in draw order; the rounds try
        # the next one of every generator still without a start.
        queue = np.argsort(~maybe, axis=1, kind="stable")
        count = maybe.sum(axis=1)
        at = np.zeros(len(pending), dtype=np.int64)
        found = np.full(len(pending), -1, dtype=np.int64)
        live = np.flatnonzero(count > 0)
        while len(live):
            cand = live * block + queue[live, at[live]]
            ok = starts_ok(world, q[cand], hand[cand], where_of[cand])
            found[live[ok]] = cand[ok]
            failed = live[~ok]
            at[failed] += 1
            live = failed[at[failed] < count[failed]]
        done = found >= 0
        rows = np.asarray(pending, dtype=np.int64)
        starts[rows[done]] = q[found[done]]
        left = rows[~done].tolist()
        pending = left
        tries += block
    return starts


__all__ = [
    "OBSTACLE_MARGIN_M",
    "START_BLOCK",
    "START_JOINT1_RAD",
    "draw_starts",
    "starts_ok",
]
