"""Closed-form IK of joints 1-3 against Pinocchio's forward kinematics."""

from __future__ import annotations

import numpy as np
import pytest

import oscar_kit as ok
from oscar_kit.errors import InvalidArgument, UnsupportedRobot
from oscar_kit.ik import ElbowArmIK


@pytest.fixture(scope="module")
def ik() -> ElbowArmIK:
    return ElbowArmIK(ok.Oscar6())


def test_dimensions_match_spec(ik: ElbowArmIK) -> None:
    # design §2: shoulder 0.60 m up, upper arm 0.50 m, elbow to hand 0.50 + 0.04 + 0.08 + 0.12 m.
    assert ik.shoulder_height_m == pytest.approx(0.60, abs=1e-12)
    assert ik.upper_arm_m == pytest.approx(0.50, abs=1e-12)
    assert ik.forearm_m == pytest.approx(0.74, abs=1e-12)


def test_every_solution_reaches_the_target_and_the_source_is_found(robot, rng) -> None:
    ik = ElbowArmIK(robot)
    counts = set()
    for q in rng.uniform(robot.lower[:3], robot.upper[:3], size=(300, 3)):
        target = robot.hand_position(robot.full_q(q))
        sols = ik.solutions(target)
        counts.add(len(sols))
        assert 1 <= len(sols) <= 4
        for s in sols:
            np.testing.assert_allclose(robot.hand_position(robot.full_q(s)), target, atol=1e-9)
            assert np.all(s >= robot.lower[:3]) and np.all(s <= robot.upper[:3])
        # The configuration the target came from is one of the solutions.
        assert np.min(np.max(np.abs(sols - q), axis=1)) < 1e-7
        nearest = ik.nearest(target, q)
        assert nearest is not None and np.max(np.abs(nearest - q)) < 1e-7
    assert {2, 4} <= counts  # the base turned half a turn is within ±170° for part of the space


def test_out_of_reach_and_bad_targets(ik: ElbowArmIK) -> None:
    assert ik.solutions([3.0, 0.0, 0.6]).shape == (0, 3)  # beyond L1 + L2
    assert ik.solutions([0.0, 0.0, 0.6]).shape == (0, 3)  # at the shoulder: inside the hole
    assert ik.nearest([3.0, 0.0, 0.6], [0.0, 0.0, 0.0]) is None
    with pytest.raises(InvalidArgument, match=r"shape \(3,\)"):
        ik.solutions([0.1, 0.2])
    with pytest.raises(InvalidArgument, match="finite"):
        ik.solutions([0.1, np.nan, 0.2])


def test_full_pace_moves_count_the_largest_joint_change(robot, rng) -> None:
    # From a configuration to a target reached by changing it by delta, the nearest solution
    # is that configuration (a small change), so the count is ceil(max |delta| / step).
    ik = ElbowArmIK(robot)
    step = np.radians(5.0)
    checked = 0
    for q in rng.uniform(robot.lower[:3] + 0.5, robot.upper[:3] - 0.5, size=(50, 3)):
        delta = rng.uniform(-0.2, 0.2, size=3)
        target = robot.hand_position(robot.full_q(q + delta))
        moves = ik.full_pace_moves(target, q, step)
        # Never more than the change that made the target (another solution may be nearer).
        assert moves <= int(np.ceil(np.max(np.abs(delta)) / step))
        if np.max(np.abs(ik.nearest(target, q) - (q + delta))) < 1e-7:
            assert moves == int(np.ceil(np.max(np.abs(delta)) / step))
            checked += 1
    assert checked >= 40
    q = np.zeros(3)
    target = robot.hand_position(robot.full_q(q))
    assert ik.full_pace_moves(target, q, step) == 0
    with pytest.raises(InvalidArgument, match="out of reach"):
        ik.full_pace_moves([3.0, 0.0, 0.6], q, step)
    with pytest.raises(InvalidArgument, match="step_rad must be a finite number > 0"):
        ik.full_pace_moves(target, q, 0.0)


def test_another_layout_is_refused(tmp_path) -> None:
    # An elbow offset sideways breaks the planar closed form: refused, not solved wrongly.
    text = ok.default_urdf_path().read_text()
    marker = '<child link="link3"/>\n    <origin xyz="0 0 0.5"'
    assert marker in text
    path = tmp_path / "offset.urdf"
    path.write_text(text.replace(marker, marker.replace('xyz="0 0 0.5"', 'xyz="0 0.1 0.5"')))
    with pytest.raises(UnsupportedRobot, match="closed form misses"):
        ElbowArmIK(ok.Oscar6(path))
