"""Reach-task rules: every ending, scoring, tunnelling, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

import oscar_kit as ok
from oscar_kit.controller import Action, Observation
from oscar_kit.errors import ControllerError, InvalidArgument, InvalidConfiguration, UnknownMode
from oscar_kit.targets import in_reach_space
from oscar_kit.task import ReachTask


class Constant:
    """Moves the controlled joints by a fixed step every move."""

    def __init__(self, dq_deg, stop_after=None):
        self.dq = np.radians(dq_deg)
        self.stop_after = stop_after

    def act(self, obs: Observation) -> Action:
        if self.stop_after is not None and obs.move >= self.stop_after:
            return Action.halt()
        return Action(self.dq.copy())


def ik(robot, target, seed_deg=(0.0, 45.0, 90.0)) -> np.ndarray:
    """Joint-1..3 configuration putting the hand at ``target`` (free-space DLS iterations)."""
    from baselines import DLSController

    solver = DLSController(robot, step_limit_deg=20.0)
    q = robot.full_q(np.radians(seed_deg))
    for _ in range(500):
        q[:3] += solver.step(q, robot.hand_position(q), np.asarray(target, dtype=float))
    np.testing.assert_allclose(robot.hand_position(q), target, atol=1e-9)
    return q


@pytest.fixture
def free_task(robot):
    return ReachTask(robot, ok.Scene([], floor=True), mode="hand")


def test_stop_and_score(robot, free_task) -> None:
    start = robot.full_q(np.radians([0, 30, 30]))
    target = robot.hand_position(robot.full_q(np.radians([0, 40, 30])))
    ep = free_task.rollout(Constant([0, 5, 0], stop_after=2), start, target)
    assert ep.outcome == "stopped" and ep.moves == 2
    np.testing.assert_allclose(ep.q[-1][:3], np.radians([0, 40, 30]), atol=1e-12)
    assert ep.final_distance_cm == pytest.approx(0.0, abs=1e-9)
    assert ep.score == pytest.approx(1.0)
    assert ep.hand.shape == (3, 3) and ep.q.shape == (3, 6)
    d0 = np.linalg.norm(robot.hand_position(start) - target) * 100
    assert ep.start_distance_cm == pytest.approx(d0)


def test_max_moves(robot, free_task) -> None:
    start = robot.full_q(np.radians([-80, 10, 10]))
    ep = free_task.rollout(Constant([1, 0, 0]), start, np.array([0.5, 0.0, 0.5]))
    assert ep.outcome == "max_moves" and ep.moves == 40
    np.testing.assert_allclose(ep.q[-1][0], math.radians(-40), atol=1e-12)
    d0, d1 = ep.start_distance_cm, ep.final_distance_cm
    assert ep.score == pytest.approx((d0 - d1) / d0)


def test_joint_limit_is_illegal_and_last_legal_position_kept(robot) -> None:
    strict = ReachTask(robot, ok.Scene([], floor=True), mode="hand", joint_limits="end")
    start = robot.full_q(np.radians([0, 0, 147]))
    ep = strict.rollout(Constant([0, 0, 5]), start, np.array([0.5, 0.0, 0.5]))
    assert ep.outcome == "illegal" and ep.moves == 0
    np.testing.assert_array_equal(ep.q[-1], start)
    np.testing.assert_allclose(ep.blocked_q[2], math.radians(152))


def test_joint_limits_saturate_by_default(robot, free_task) -> None:
    assert free_task.joint_limits == "saturate"
    start = robot.full_q(np.radians([0, 0, 147]))
    ep = free_task.rollout(Constant([0, 0, 5]), start, np.array([0.5, 0.0, 0.5]))
    assert ep.outcome == "max_moves" and ep.joint_limits == "saturate"
    # The elbow stops at its +150 deg limit and stays there; the trial goes on.
    np.testing.assert_allclose(ep.q[1:, 2], math.radians(150.0))


def test_floor_is_illegal(robot) -> None:
    task = ReachTask(robot, ok.Scene([], floor=True), mode="hand")
    # Upper arm horizontal, forearm 30 deg down: the hand is 0.6 - 0.74 sin(q3) high, so it
    # reaches the floor between q3 = 45 deg (bottom 2.7 cm up) and q3 = 50 deg (1.7 cm below).
    start = robot.full_q(np.radians([0, 90, 30]))
    ep = task.rollout(Constant([0, 0, 5]), start, np.array([0.5, 0.0, 0.5]))
    assert ep.outcome == "illegal" and ep.moves == 3
    np.testing.assert_allclose(ep.q[-1][2], np.radians(45))
    assert robot.hand_position(ep.q[-1])[2] - 0.05 == pytest.approx(
        0.6 - 0.74 * np.sin(np.radians(45)) - 0.05
    )
    assert [c.kind for c in ep.contacts] == ["floor"]


def test_collision_ends_trial_before_entering_the_box(robot) -> None:
    scene = ok.paper_scene(2)
    task = ReachTask(robot, scene, mode="hand")
    box = scene.obstacles[0]
    # The hand 0.5 m from the axis at box height, 40 deg round; sweeping joint 1 brings it into
    # the box (azimuth -15 deg), whose near corner at that radius is ~2 deg from +x.
    start = ik(robot, [0.5 * np.cos(np.radians(40)), 0.5 * np.sin(np.radians(40)), 0.5])
    ep = task.rollout(Constant([-5, 0, 0]), start, np.array([0.5, -0.6, 0.5]))
    assert ep.outcome == "collision"
    assert ep.contacts and ep.contacts[0].other == box.name
    assert box.distance(robot.hand_position(ep.q[-1]))[0] >= 0.05


def test_full_arm_substeps_prevent_tunnelling(robot) -> None:
    # A horizontal arm (z = 0.6) swept by joint 1 from +12 to -12 deg across a 1 cm wall at
    # x 0.7..0.9: at both ends the arm passes the wall's x range >= 0.14 m to its side, so only
    # intermediate configurations touch it.
    wall = ok.box([0.8, 0.0, 0.6], [0.2, 0.01, 0.2], name="wall")
    scene = ok.Scene([wall])
    q_before = robot.full_q(np.radians([12, 90, 0]))
    q_after = robot.full_q(np.radians([-12, 90, 0]))
    end_only = ok.CollisionChecker(robot, scene, mode="full_arm")
    assert not end_only.in_collision(q_before) and not end_only.in_collision(q_after)
    full = ReachTask(robot, scene, mode="full_arm")
    outcome, _, contacts = full.check_move(q_before, q_after)
    assert outcome == "collision" and contacts[0].other == "wall"
    assert full.substeps(np.radians([5, 0, 0])) >= 8
    hand = ReachTask(robot, scene, mode="hand")  # the paper's end-position rule
    assert hand.check_move(q_before, q_after)[0] is None


def test_rollout_records_hand_positions(robot, free_task) -> None:
    start = robot.full_q(np.radians([0, 30, 30]))
    ep = free_task.rollout(Constant([1, -1, 2]), start, np.array([0.6, 0.2, 0.4]))
    for q, hand in zip(ep.q, ep.hand, strict=True):
        np.testing.assert_allclose(robot.hand_position(q), hand)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (Action(np.zeros(2)), r"shape \(3,\)"),
        (Action(np.array([0.0, np.nan, 0.0])), "must be finite"),
        (Action(np.radians([6.0, 0, 0])), "step limit of this task is 5 deg"),
        (np.zeros(3), "must return an oscar_kit.Action"),
    ],
)
def test_bad_controller_output(robot, free_task, action, message) -> None:
    start = robot.full_q(np.radians([0, 30, 30]))
    with pytest.raises(ControllerError, match=message):
        free_task.rollout(lambda obs: action, start, np.array([0.5, 0, 0.5]))


def test_bad_start_and_target(robot, free_task) -> None:
    with pytest.raises(InvalidConfiguration, match="outside their limits"):
        free_task.rollout(Constant([0, 0, 0]), robot.full_q([0, 2.5, 0]), [0.5, 0, 0.5])
    with pytest.raises(InvalidConfiguration, match="shape"):
        free_task.rollout(Constant([0, 0, 0]), np.zeros(3), [0.5, 0, 0.5])
    with pytest.raises(InvalidArgument, match="target must be 3 finite"):
        free_task.rollout(Constant([0, 0, 0]), robot.neutral(), [0.5, np.nan, 0.5])
    boxed = ReachTask(robot, ok.paper_scene(2), mode="hand")
    in_box = ik(robot, ok.paper_placements()[2].center)
    with pytest.raises(InvalidConfiguration, match="not collision-free.*hand-box2"):
        boxed.rollout(Constant([0, 0, 0]), in_box, [0.5, 0, 0.5])
    with pytest.raises(UnknownMode):
        ReachTask(robot, ok.paper_scene(0), mode="both")  # type: ignore[arg-type]
    with pytest.raises(InvalidArgument, match="max_moves"):
        ReachTask(robot, ok.paper_scene(0), max_moves=0)


def test_sampled_starts_are_legal_and_in_the_reach_space(robot) -> None:
    rng = np.random.default_rng(7)
    for k in range(12):
        task = ReachTask(robot, ok.paper_scene(k), mode="hand")
        full = ok.CollisionChecker(robot, task.scene, mode="full_arm")
        for _ in range(20):
            q = task.sample_start(rng)
            hand = robot.hand_position(q)
            assert robot.within_limits(q) and not full.in_collision(q)
            assert task.scene.obstacle_distance(hand) >= 0.07
            assert in_reach_space(hand)
            assert np.all(q[3:] == 0.0)


def test_observation_offset_is_in_the_camera_frame(robot, free_task) -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        q = free_task.sample_start(rng)
        target = rng.uniform([0.3, -0.5, 0.1], [0.9, 0.5, 0.9])
        obs = free_task.observe(q, target, 0)
        rotation = robot.frame_transform(q, "camera")[:3, :3]
        offset = rotation.T @ (target - robot.hand_position(q))
        np.testing.assert_allclose(obs.offset_camera_m, offset, atol=1e-15)
        np.testing.assert_allclose(obs.offset_cm, np.clip(offset * 100, -10, 10))
        np.testing.assert_allclose(obs.vector[3:], obs.sensors_cm)
    # Arm straight up: the camera frame is aligned with the world.
    up = free_task.observe(robot.neutral(), np.array([0.0, 0.03, 1.80]), 0)
    np.testing.assert_allclose(up.offset_cm, [0.0, 3.0, -4.0], atol=1e-12)


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_batched_starts_equal_one_at_a_time_draws(robot, mode: str) -> None:
    from oscar_kit.task import sample_starts_by_task

    tasks = [ReachTask(robot, ok.paper_scene(k), mode=mode) for k in (0, 6, 11)]
    picks = [tasks[i % 3] for i in range(120)]
    one = np.array([t.sample_start(np.random.default_rng([4, i])) for i, t in enumerate(picks)])
    batched = sample_starts_by_task(picks, [np.random.default_rng([4, i]) for i in range(120)])
    np.testing.assert_array_equal(batched, one)
    # All scenes in one batch, through a world holding the tasks' scenes.
    from oscar_kit.world import World

    world = World(robot, [t.scene for t in tasks])
    rngs = [np.random.default_rng([4, i]) for i in range(120)]
    np.testing.assert_array_equal(sample_starts_by_task(picks, rngs, world), one)
    np.testing.assert_array_equal(
        tasks[1].sample_starts([np.random.default_rng([4, i]) for i in range(5)]),
        [tasks[1].sample_start(np.random.default_rng([4, i])) for i in range(5)],
    )
    with pytest.raises(InvalidArgument, match="one generator per task"):
        sample_starts_by_task(picks, [])


def test_reach_space_screen_keeps_every_exact_pass(rng) -> None:
    from oscar_kit.targets import maybe_in_reach_space

    # Points on and around every bound of the reach space.
    hands = rng.uniform([-1.2, -1.2, 0.0], [1.2, 1.2, 1.1], size=(20000, 3))
    hands[:2000, 2] = 0.06 + rng.choice([-1e-12, 0.0, 1e-12], size=2000)
    hands[2000:4000, 2] = 1.0 + rng.choice([-1e-12, 0.0, 1e-12], size=2000)
    exact = np.array([in_reach_space(h) for h in hands])
    screen = maybe_in_reach_space(hands)
    assert np.all(screen[exact]) and exact.sum() > 1000
    bulk = np.arange(len(hands)) >= 4000
    assert not np.any(screen[bulk & ~exact])  # away from the bounds it decides exactly


def test_no_start_found_raises(robot) -> None:
    # A box filling the whole reach space: no start keeps the margin.
    task = ReachTask(robot, ok.Scene([ok.box([0.0, 0.0, 1.0], [4.0, 4.0, 2.0])]))
    with pytest.raises(InvalidArgument, match="no legal start found in 20 draws"):
        task.sample_starts([np.random.default_rng(0)], max_tries=20)
    with pytest.raises(InvalidArgument, match="no legal start found in 20 draws"):
        task.sample_start(np.random.default_rng(0), max_tries=20)
