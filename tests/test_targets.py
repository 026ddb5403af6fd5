"""The shipped target set is the seeded procedure's output, bit for bit."""

from __future__ import annotations

import math

import numpy as np

import oscar_kit as ok
from oscar_kit.targets import generate_targets, in_reach_space, load_targets, save_targets


def test_shipped_targets_regenerate_bit_for_bit(robot) -> None:
    shipped = ok.paper_targets()
    fresh = generate_targets(robot)
    assert shipped.seed == fresh.seed == 1996
    assert shipped.positions.shape == (450, 3)
    assert shipped.train.shape == (400, 3) and shipped.test.shape == (50, 3)
    assert np.array_equal(shipped.positions, fresh.positions)
    assert np.array_equal(shipped.joints, fresh.joints)


def test_targets_follow_the_rules(robot) -> None:
    targets = ok.paper_targets()
    free = ok.CollisionChecker(robot, ok.Scene([], floor=True), mode="full_arm")
    for p, q3 in zip(targets.positions, targets.joints, strict=True):
        assert 0.06 < p[2] <= 1.0
        assert math.hypot(p[0], p[1]) >= 0.30
        assert abs(math.atan2(p[1], p[0])) <= math.pi / 2
        assert abs(q3[0]) <= math.pi / 2
        q = robot.full_q(q3)
        np.testing.assert_allclose(robot.hand_position(q), p, atol=1e-12)
        assert robot.within_limits(q) and not free.in_collision(q)
        assert in_reach_space(p)


def test_round_trip(tmp_path) -> None:
    targets = generate_targets(n=20, n_train=15, seed=3)
    save_targets(targets, str(tmp_path / "t.npz"))
    back = load_targets(str(tmp_path / "t.npz"))
    assert np.array_equal(back.positions, targets.positions) and back.n_train == 15
