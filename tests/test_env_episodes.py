"""Episodes run through OscarReach-v0 equal ReachTask.rollout episodes.

The same controller, start, target and placement are run twice: by ``ReachTask.rollout`` and,
closed loop, through the Gymnasium environment's ``reset``/``step`` (the controller sees the
observation at the environment's current ``info["q"]``, and its move is sent as the 7-vector
the environment decodes). Both runs must visit the same configurations and end the same way,
and the environment's rewards must be the episode's changes in score.
"""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest

import oscar_kit as ok
import oscar_kit.env  # registers the environment
from baselines.dls import DLSController
from oscar_kit.controller import TwoStageController

# (controller, step limit [deg], max moves): the paper's two stages, the DLS baseline and the
# two stages in one trial.
KINDS = {
    "primary": (5.0, 40),
    "secondary": (1.0, 40),
    "dls": (5.0, 40),
    "two_stage": (5.0, 80),
}


def _controller(kind: str, mode: str, robot: ok.Oscar6):
    if kind in ("primary", "secondary"):
        return ok.load_pretrained(kind, mode)
    if kind == "dls":
        return DLSController(robot)
    return TwoStageController(
        ok.load_pretrained("primary", mode), ok.load_pretrained("secondary", mode)
    )


def _action_vector(action: ok.Action, step_limit_rad: float) -> np.ndarray:
    """The environment's action for a controller's move: per joint, ``dir`` the step's sign and
    ``mag`` its size as a fraction of the step limit; ``override > 0`` to stop."""
    out = np.zeros(7)
    if action.stop:
        out[6] = 1.0
        return out
    dq = np.asarray(action.dq, dtype=float)
    out[0:6:2] = np.sign(dq)
    out[1:6:2] = np.abs(dq) / step_limit_rad
    out[6] = -1.0
    return out


def _run_env(env, task, controller, seed: int, placement: int, split: str) -> dict:
    """One closed-loop episode through ``env``; the controller's observations come from
    ``task.observe`` (what ``rollout`` shows it) at the environment's configuration."""
    obs, info = env.reset(seed=seed, options={"placement": placement, "split": split})
    assert info["placement"] == placement and info["outcome"] is None and info["moves"] == 0
    target = getattr(ok.paper_targets(), split)[info["target_index"]]
    reset = getattr(controller, "reset", None)
    if callable(reset):
        reset()
    step_limit_rad = math.radians(env.step_limit_deg)
    qs, rewards, infos = [info["q"]], [], [info]
    terminated = truncated = False
    while not (terminated or truncated):
        seen = task.observe(info["q"], target, info["moves"])
        np.testing.assert_array_equal(obs, seen.vector.astype(np.float32))
        if isinstance(controller, ok.ControllerNetwork):
            action = controller.outputs(seen.vector)  # the network's 7 outputs, as they are
        else:
            action = _action_vector(controller.act(seen), step_limit_rad)
        obs, reward, terminated, truncated, info = env.step(action)
        assert sum(info["reward_terms"].values()) == pytest.approx(reward)
        qs.append(info["q"])
        rewards.append(reward)
        infos.append(info)
    return {
        "q": np.array(qs),
        "rewards": np.array(rewards),
        "infos": infos,
        "target": target,
        "terminated": terminated,
        "truncated": truncated,
    }


def _rules(controller, mode: str, step_limit_deg: float, max_moves: int) -> ok.ReachRules:
    """A network's own recorded rules (its sensors, its decoding of the magnitudes:
    ``full_step_at``); a two-stage controller's, its primary's, at the pair's move budget and
    with the paper's decoding (the controller decodes its stages' magnitudes itself and its
    moves are sent as fractions of the step limit); else the task's under saturating
    limits."""
    if isinstance(controller, TwoStageController) and controller.rules is not None:
        return controller.rules.replace(max_moves=max_moves, full_step_at=1.0)
    if isinstance(controller, ok.ControllerNetwork):
        rules = controller.rules
        assert (rules.mode, rules.step_limit_deg, rules.max_moves) == (
            mode,
            step_limit_deg,
            max_moves,
        )
        return rules
    return ok.ReachRules(
        mode=mode, step_limit_deg=step_limit_deg, max_moves=max_moves, joint_limits="saturate"
    )


def _env(rules: ok.ReachRules) -> gym.Env:
    return gym.make("OscarReach-v0", rules=rules).unwrapped


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
@pytest.mark.parametrize("kind", list(KINDS))
def test_env_episodes_equal_rollout_episodes(robot, mode, kind) -> None:
    step, max_moves = KINDS[kind]
    controller = _controller(kind, mode, robot)
    rules = _rules(controller, mode, step, max_moves)
    env = _env(rules)
    exact = isinstance(controller, ok.ControllerNetwork)  # raw outputs: the very same decode
    outcomes = set()
    longest = 0
    # Rounds of one trial per placement, until the comparison has met more than one way of
    # ending (a good primary ends most trials by running out of moves).
    rounds = itertools.product(range(10), range(ok.N_PAPER_PLACEMENTS))
    for repeat, placement in rounds:
        seed = 31 * placement + len(kind) + 1000 * repeat
        split = ("train", "test")[placement % 2]
        task = ok.ReachTask(robot, ok.paper_scene(placement), rules=rules)
        run = _run_env(env, task, controller, seed, placement, split)
        episode = task.rollout(controller, run["q"][0], run["target"])
        last = run["infos"][-1]

        # Same outcome and end flags.
        assert last["outcome"] == episode.outcome, (placement, seed)
        assert run["terminated"] == (episode.outcome != "max_moves")
        assert run["truncated"] == (episode.outcome == "max_moves")
        assert all(i["outcome"] is None for i in run["infos"][:-1])
        # Same configurations: a stop or a refused move leaves the arm where it was.
        env_q = run["q"]
        if run["terminated"]:
            np.testing.assert_array_equal(env_q[-1], env_q[-2])
            env_q = env_q[:-1]
        assert env_q.shape == episode.q.shape, (placement, seed, episode.outcome)
        if exact:
            np.testing.assert_array_equal(env_q, episode.q)
        else:  # |dq| / step * step may differ from |dq| in the last bit
            np.testing.assert_allclose(env_q, episode.q, rtol=0.0, atol=1e-12)
        assert [i["moves"] for i in run["infos"]][-1] == episode.moves
        # Same final distance and score.
        assert last["distance_cm"] == pytest.approx(episode.final_distance_cm, rel=1e-12)
        assert last["score"] == pytest.approx(episode.score, abs=1e-12)
        # Rewards: the change in score at each move (0 for the closing stop or refusal),
        # summing to the episode's score.
        d = np.linalg.norm(episode.hand - episode.target, axis=1)
        expected = (d[:-1] - d[1:]) / d[0]
        if run["terminated"]:
            expected = np.append(expected, 0.0)
        np.testing.assert_allclose(run["rewards"], expected, rtol=0.0, atol=1e-12)
        assert run["rewards"].sum() == pytest.approx(episode.score, abs=1e-12)
        outcomes.add(episode.outcome)
        longest = max(longest, episode.moves)
        if placement == ok.N_PAPER_PLACEMENTS - 1 and len(outcomes) >= 2 and longest >= 20:
            break
    # The comparison covers more than one way of ending, and long episodes.
    assert len(outcomes) >= 2 and longest >= 20, (outcomes, longest)
