"""OscarReach-v0 follows Gymnasium's API."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import oscar_kit.env  # noqa: F401  (registers the environment)
from oscar_kit.errors import (
    ControllerError,
    InvalidArgument,
    InvalidPlacement,
    InvalidTarget,
    UnknownName,
)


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


def test_observation_is_the_papers_input(env) -> None:
    obs, info = env.reset(seed=4, options={"split": "test"})
    task = env._task
    expected = task.observe(info["q"], env._target, 0).vector
    np.testing.assert_allclose(obs, expected.astype(np.float32))
    assert np.all(np.abs(obs[:3]) <= 10.0) and np.all((obs[3:] >= 0) & (obs[3:] <= 10.0))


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
