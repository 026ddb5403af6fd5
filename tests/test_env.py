"""OscarReach-v0 follows Gymnasium's API."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import oscar_kit as ok
import oscar_kit.env  # registers the environment
from oscar_kit.errors import (
    ControllerError,
    InvalidArgument,
    InvalidPlacement,
    InvalidTarget,
    UnknownName,
)

from .reference import UrdfKinematics, sensor_readings_cm


@pytest.fixture(scope="module")
def env():
    return gym.make("OscarReach-v0").unwrapped


def test_check_env(env) -> None:
    check_env(env, skip_render_check=True)


def test_spaces(env) -> None:
    assert env.observation_space.shape == (9,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (7,) and env.action_space.dtype == np.float32


def _run(env, seed, actions_seed):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(actions_seed)
    trace = [obs]
    total = 0.0
    while True:
        action = env.action_space.sample()
        action[6] = -1.0  # never stop
        obs, reward, terminated, truncated, info = env.step(action)
        assert sum(info["reward_terms"].values()) == pytest.approx(reward)
        total += reward
        trace.append(obs)
        if terminated or truncated:
            return np.array(trace), total, info, terminated, truncated


def test_seeded_rollouts_repeat_and_rewards_sum_to_score(env) -> None:
    a, total_a, info_a, *_ = _run(env, 11, 5)
    b, total_b, _, *_ = _run(env, 11, 5)
    np.testing.assert_array_equal(a, b)
    assert total_a == total_b
    assert total_a == pytest.approx(info_a["score"])
    c, *_ = _run(env, 12, 5)
    assert not np.array_equal(a[0], c[0])


def test_truncated_at_40_moves_and_terminated_on_stop(env) -> None:
    _, info = env.reset(seed=0, options={"placement": 3, "target": 4})
    assert info["placement"] == 3 and info["target_index"] == 4
    still = np.array([1, 0, 1, 0, 1, 0, -1], dtype=np.float32)  # magnitude 0: no motion
    for move in range(40):
        _, reward, terminated, truncated, info = env.step(still)
        assert not terminated
        assert truncated == (move == 39)
    assert info["outcome"] == "max_moves"
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.array([0, 0, 0, 0, 0, 0, 1], np.float32))
    assert terminated and not truncated and info["outcome"] == "stopped" and reward == 0.0


def _expected_observation(fk: UrdfKinematics, q, target, placement) -> np.ndarray:
    """The paper's 9 inputs from first principles: target - hand [cm] along the end-effector
    camera's axes (yourdfpy's pose of the camera frame: its rotation's columns are the camera
    axes in the world), each capped to +-10 cm, then the six sensors (tests/reference.py)."""
    hand = fk.pose(q, "hand")[:3, 3]
    camera_axes = fk.pose(q, "camera")[:3, :3]
    offset_cm = np.clip(100.0 * camera_axes.T @ (target - hand), -10.0, 10.0)
    scene = ok.paper_scene(placement)
    boxes = [(o.pose, o.extents) for o in scene.obstacles]
    return np.concatenate([offset_cm, sensor_readings_cm(hand, boxes, scene.floor)])


def test_observation_is_the_papers_input(env) -> None:
    fk = UrdfKinematics(str(ok.default_urdf_path()))
    targets = ok.paper_targets()
    primary = ok.load_pretrained("primary", "hand")  # drives the hand close to the targets
    uncapped = sensed = steps = 0
    for seed in range(32):
        split = ("train", "test")[seed % 2]
        obs, info = env.reset(seed=seed, options={"split": split})
        target = getattr(targets, split)[info["target_index"]]
        done = False
        while True:
            expected = _expected_observation(fk, info["q"], target, info["placement"])
            assert obs.dtype == np.float32 and obs.shape == (9,)
            np.testing.assert_allclose(obs, expected, rtol=1e-6, atol=1e-6)  # float32 rounding
            assert np.all(np.abs(obs[:3]) <= 10.0) and np.all((obs[3:] >= 0) & (obs[3:] <= 10.0))
            uncapped += int(np.sum(np.abs(expected[:3]) < 9.9))
            sensed += int(np.sum(expected[3:] < 10.0))
            steps += 1
            if done:
                break
            action = primary.outputs(obs).astype(np.float32)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
    # The camera rotation is visible only in components below the cap: many occur, and the
    # sensors see something often enough to be checked too.
    assert uncapped >= 100 and sensed >= 15 and steps >= 100, (uncapped, sensed, steps)


def test_bad_reset_and_step(env) -> None:
    with pytest.raises(InvalidPlacement):
        env.reset(options={"placement": 12})
    with pytest.raises(InvalidTarget):
        env.reset(options={"target": 400})
    with pytest.raises(UnknownName, match="split"):
        env.reset(options={"split": "val"})
    with pytest.raises(InvalidArgument, match="unknown reset options"):
        env.reset(options={"box": 1})
    env.reset(seed=0)
    with pytest.raises(ControllerError, match=r"shape \(7,\)"):
        env.step(np.zeros(6, np.float32))
    with pytest.raises(ControllerError, match="finite"):
        env.step(np.full(7, np.nan, np.float32))
