"""The native vector env equals N single envs under SyncVectorEnv, step for step."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import oscar_kit.env  # noqa: F401  (registers OscarReach-v0)
from oscar_kit.errors import ControllerError
from oscar_kit.vector_env import OscarReachVectorEnv


def _same_info(a: dict, b: dict, where: str = "info") -> None:
    assert set(a) == set(b), (where, sorted(set(a) ^ set(b)))
    for key in a:
        if isinstance(a[key], dict):
            _same_info(a[key], b[key], f"{where}.{key}")
        elif a[key].dtype == object:
            assert list(a[key]) == list(b[key]), (where, key)
        else:
            assert a[key].dtype == b[key].dtype, (where, key, a[key].dtype, b[key].dtype)
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{where}.{key}")


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.uniform(-1.0, 1.0, size=(n, 7)).astype(np.float32)
    a[:, 1:6:2] = np.abs(a[:, 1:6:2])
    a[:, 6] = np.where(rng.uniform(size=n) < 0.03, 0.5, -1.0)  # now and then: stop
    return a


@pytest.mark.parametrize(("mode", "joint_limits"), [("hand", "saturate"), ("full_arm", "end")])
def test_vector_env_equals_sync_vector_env(mode: str, joint_limits: str) -> None:
    n = 4
    native = gym.make_vec(
        "OscarReach-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        mode=mode,
        joint_limits=joint_limits,
    )
    sync = gym.make_vec(
        "OscarReach-v0", num_envs=n, vectorization_mode="sync", mode=mode, joint_limits=joint_limits
    )
    assert isinstance(native.unwrapped, OscarReachVectorEnv)
    obs_a, info_a = native.reset(seed=7)
    obs_b, info_b = sync.reset(seed=7)
    np.testing.assert_array_equal(obs_a, obs_b)
    _same_info(info_a, info_b)
    rng = np.random.default_rng(0)
    ends: set[str] = set()
    resets = 0
    for step in range(90):
        actions = _actions(rng, n)
        out_a = native.step(actions)
        out_b = sync.step(actions)
        for k, name in enumerate(("obs", "reward", "terminated", "truncated")):
            np.testing.assert_array_equal(out_a[k], out_b[k], err_msg=f"step {step}: {name}")
        _same_info(out_a[4], out_b[4], f"step {step}")
        assert native.observation_space.contains(out_a[0])
        done = out_a[2] | out_a[3]
        ends.update(o for o, d in zip(out_a[4]["outcome"], done, strict=True) if d)
        resets += int(np.sum(done))
    # Episodes ended every way, and were reset, or the comparison would prove little.
    assert resets >= 6 and {"max_moves", "stopped"} <= ends and len(ends) >= 3
    native.close()
    sync.close()


def test_vector_env_rejects_bad_actions_and_sizes() -> None:
    env = OscarReachVectorEnv(num_envs=3)
    env.reset(seed=0)
    with pytest.raises(ControllerError, match="3 finite 7-vectors"):
        env.step(np.zeros((2, 7)))
    bad = np.zeros((3, 7))
    bad[1, 0] = np.nan
    with pytest.raises(ControllerError):
        env.step(bad)
    with pytest.raises(ValueError, match="num_envs"):
        OscarReachVectorEnv(num_envs=0)
