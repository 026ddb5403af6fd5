"""Oscar6 kinematics against yourdfpy and finite differences; input validation."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yourdfpy

import oscar_kit as ok
from oscar_kit.errors import InvalidConfiguration, UnknownFrame, URDFError

from .conftest import random_configurations


def test_urdf_loads_and_validates_in_yourdfpy() -> None:
    urdf = yourdfpy.URDF.load(
        str(ok.default_urdf_path()), build_collision_scene_graph=True, load_collision_meshes=True
    )
    assert urdf.validate(), urdf.errors
    assert len(urdf.collision_scene.geometry) == 8
    assert urdf.actuated_joint_names == [f"joint{i}" for i in range(1, 7)]
    assert "camera" in urdf.link_map and "hand" in urdf.link_map


def test_spec_dimensions(robot: ok.Oscar6) -> None:
    assert robot.joint_names == tuple(f"joint{i}" for i in range(1, 7))
    assert robot.controlled == (0, 1, 2)
    limits_deg = np.degrees(robot.upper)
    np.testing.assert_allclose(limits_deg, [170, 110, 150, 180, 120, 180])
    np.testing.assert_array_equal(robot.lower, -robot.upper)
    # Pointing straight up at q = 0; the shoulder is 0.60 m above the floor; reach 1.24 m.
    np.testing.assert_allclose(robot.hand_position(robot.neutral()), [0, 0, 1.84], atol=1e-12)
    shoulder = robot.frame_transform(robot.neutral(), "link2")[:3, 3]
    np.testing.assert_allclose(shoulder, [0, 0, 0.60], atol=1e-12)
    q = np.radians([0, 90, 0, 0, 0, 0])
    np.testing.assert_allclose(robot.hand_position(q), [1.24, 0, 0.60], atol=1e-12)
    radii = {s.link: s.size[0] for s in robot.collision_shapes}
    assert radii == {
        "base_link": 0.12,
        "link1": 0.09,
        "link2": 0.06,
        "link3": 0.05,
        "link4": 0.04,
        "link5": 0.04,
        "link6": 0.04,
        "hand": 0.05,
    }
    hand = next(s for s in robot.collision_shapes if s.link == "hand")
    assert hand.kind == "sphere"
    np.testing.assert_array_equal(hand.origin, np.eye(4))


def test_forward_kinematics_matches_yourdfpy(robot: ok.Oscar6, rng: np.random.Generator) -> None:
    urdf = yourdfpy.URDF.load(str(robot.urdf_path), load_meshes=False)
    configs = random_configurations(robot, rng, 500)
    worst = 0.0
    for q in configs:
        urdf.update_cfg(dict(zip(robot.joint_names, q, strict=True)))
        ours = robot.link_transforms(q)
        assert set(ours) == set(urdf.link_map)
        for link, pose in ours.items():
            theirs = urdf.get_transform(link, "base_link")
            worst = max(worst, float(np.max(np.abs(pose - theirs))))
        np.testing.assert_allclose(
            robot.hand_position(q), urdf.get_transform("hand", "base_link")[:3, 3], atol=1e-9
        )
    assert worst <= 1e-9


def test_hand_jacobian_matches_central_differences(
    robot: ok.Oscar6, rng: np.random.Generator
) -> None:
    eps = 1e-6
    for q in random_configurations(robot, rng, 100):
        jac = robot.hand_jacobian(q)
        assert jac.shape == (3, 6)
        fd = np.empty((3, 6))
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = eps
            fd[:, j] = (robot.hand_position(q + dq) - robot.hand_position(q - dq)) / (2 * eps)
        np.testing.assert_allclose(jac, fd, atol=1e-6)


def test_update_caches_and_stored_q_is_read_only(robot: ok.Oscar6) -> None:
    q = np.radians([10, 20, 30, 0, 0, 0])
    stored = robot.update(q)
    assert not stored.flags.writeable
    with pytest.raises(ValueError):
        stored[0] = 1.0
    q[0] = 0.5  # mutating the caller's array must not corrupt the cache
    np.testing.assert_allclose(robot.q, np.radians([10, 20, 30, 0, 0, 0]))
    np.testing.assert_allclose(robot.hand_position(q), robot.hand_position(q.copy()))


def test_accepts_lists_and_ints(robot: ok.Oscar6) -> None:
    np.testing.assert_allclose(robot.hand_position([0, 0, 0, 0, 0, 0]), [0, 0, 1.84])


def test_limits_and_legality(robot: ok.Oscar6) -> None:
    q = np.zeros(6)
    assert robot.within_limits(q)
    q[1] = math.radians(111)
    assert not robot.within_limits(q)
    assert robot.limit_violations(q) == ("joint2",)
    with pytest.raises(InvalidConfiguration, match=r"joint2: -110\.\.110 deg"):
        robot.check_within_limits(q)


def test_full_q(robot: ok.Oscar6) -> None:
    np.testing.assert_array_equal(robot.full_q([0.1, 0.2, 0.3]), [0.1, 0.2, 0.3, 0, 0, 0])
    with pytest.raises(InvalidConfiguration, match="3 finite numbers"):
        robot.full_q([0.1, 0.2])


@pytest.mark.parametrize(
    ("q", "message"),
    [
        (np.zeros(5), r"shape \(6,\) for joints joint1, joint2"),
        (np.zeros((2, 6)), r"shape \(6,\)"),
        ([0, 0, np.nan, 0, 0, 0], "non-finite values at joint3"),
        ([0, 0, 0, np.inf, 0, 0], "non-finite values at joint4"),
        (["a"] * 6, "must be 6 numbers"),
    ],
)
def test_bad_configuration_raises(robot: ok.Oscar6, q: object, message: str) -> None:
    with pytest.raises(InvalidConfiguration, match=message):
        robot.hand_position(q)  # type: ignore[arg-type]
    with pytest.raises(ok.OscarError):
        robot.hand_jacobian(q)  # type: ignore[arg-type]


def test_unknown_frame_lists_valid_frames(robot: ok.Oscar6) -> None:
    with pytest.raises(UnknownFrame, match="valid frames are: .*'hand'") as info:
        robot.frame_transform(robot.neutral(), "gripper")
    assert "camera" in info.value.valid
    with pytest.raises(UnknownFrame, match="'gripper'"):
        ok.Oscar6(hand_frame="gripper")
    with pytest.raises(UnknownFrame, match="'joint9'"):
        ok.Oscar6(controlled=("joint1", "joint9"))


def test_missing_urdf(tmp_path: Path) -> None:
    with pytest.raises(URDFError, match="URDF file not found"):
        ok.Oscar6(tmp_path / "nope.urdf")


def test_malformed_urdf(tmp_path: Path) -> None:
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(URDFError, match="cannot parse URDF"):
        ok.Oscar6(bad)


def test_continuous_joint_rejected(tmp_path: Path) -> None:
    text = (
        ok.default_urdf_path()
        .read_text()
        .replace('<joint name="joint6" type="revolute">', '<joint name="joint6" type="continuous">')
    )
    path = tmp_path / "cont.urdf"
    path.write_text(text)
    with pytest.raises(URDFError, match="continuous"):
        ok.Oscar6(path)


def test_another_urdf_loads_the_same_way(tmp_path: Path) -> None:
    # A variant with a 10 cm longer forearm: the hand moves up by exactly that much.
    text = ok.default_urdf_path().read_text()
    marker = (
        '<joint name="joint4" type="revolute">\n    <parent link="link3"/>\n'
        '    <child link="link4"/>\n    <origin xyz="0 0 0.5"'
    )
    assert marker in text
    path = tmp_path / "long.urdf"
    path.write_text(text.replace(marker, marker.replace('xyz="0 0 0.5"', 'xyz="0 0 0.6"')))
    robot = ok.Oscar6(path)
    np.testing.assert_allclose(robot.hand_position(robot.neutral()), [0, 0, 1.94], atol=1e-12)
    assert robot.urdf_path == path.resolve()


def test_describe_mentions_joints(robot: ok.Oscar6) -> None:
    text = robot.describe()
    assert "joint1" in text and "(controlled)" in text and "sphere" in text
