"""``full_step_at``: a network's magnitude unit takes the full step at an activation below 1.

The paper normalises the magnitude sigmoid to [0, 5°], so a joint never quite takes the full
step; ``ReachRules(full_step_at=a)`` moves it by ``min(1, magnitude / a)`` of the step limit.
Checked against the closed form, on every back-end (the numpy step loop bit for bit against
the serial reference, the compiled loops to their rounding), and through the files and configs
that record it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import oscar_kit as ok
from oscar_kit.bench.workloads import moving_networks
from oscar_kit.controller import decode_action, decode_actions
from oscar_kit.errors import InvalidArgument
from oscar_kit.evaluation import protocol_trials
from oscar_kit.evolution import EvolutionConfig
from oscar_kit.network import ControllerNetwork, network_digest
from oscar_kit.reach import ReachRules
from oscar_kit.rollout import BatchedBackend, SerialBackend, TrialBatch


def test_decoding_matches_the_closed_form() -> None:
    out = np.array([[0.3, 0.2, -1.0, 0.8, 2.0, 0.999, -1.0]])
    step = math.radians(5.0)
    _, paper = decode_actions(out, step)
    _, full = decode_actions(out, step, 0.8)
    assert np.array_equal(paper[0], np.array([0.2, -0.8, 0.999]) * step)
    assert np.allclose(full[0], np.array([0.25, -1.0, 1.0]) * step, rtol=0, atol=1e-15)
    # 1.0 is the paper's decoding to the bit
    assert np.array_equal(decode_actions(out, step, 1.0)[1], paper)
    assert np.array_equal(decode_action(out[0], step, 0.8).dq, full[0])


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.5, math.nan, "0.8", True])
def test_invalid_values_are_refused(bad: object) -> None:
    with pytest.raises(InvalidArgument, match="full_step_at must be a number in"):
        ReachRules(full_step_at=bad)  # type: ignore[arg-type]
    with pytest.raises(InvalidArgument, match="full_step_at"):
        EvolutionConfig(full_step_at=bad)  # type: ignore[arg-type]


def test_rules_round_trip_and_paper_files_unchanged() -> None:
    paper = ReachRules()
    assert "full_step_at" not in paper.to_dict()
    rules = ReachRules(full_step_at=0.8)
    assert rules.to_dict()["full_step_at"] == 0.8
    assert ReachRules.from_dict(rules.to_dict()) == rules
    assert ReachRules.from_dict(paper.to_dict()).full_step_at == 1.0
    assert EvolutionConfig(full_step_at=0.8).rules.full_step_at == 0.8


@pytest.mark.parametrize("mode", ok.MODES)
def test_every_backend_decodes_alike(robot: ok.Oscar6, mode: str) -> None:
    n = 200 if mode == "hand" else 40
    trials = TrialBatch.from_trials(protocol_trials(robot, 3)[0][:n])
    w_in, w_out = moving_networks(np.random.default_rng(5), n)
    moves = 40 if mode == "hand" else 8
    rules = ReachRules.primary(mode, max_moves=moves, full_step_at=0.7)
    want = SerialBackend(robot).run_rules(w_in, w_out, trials, rules)
    step_loop = BatchedBackend(robot, fused=False).run_rules(w_in, w_out, trials, rules)
    for name in ("outcome", "moves", "final_q", "final_distance_cm"):
        assert np.array_equal(getattr(step_loop, name), getattr(want, name)), name
    compiled = BatchedBackend(robot).run_rules(w_in, w_out, trials, rules)
    assert np.array_equal(compiled.outcome, want.outcome)
    assert np.array_equal(compiled.moves, want.moves)
    assert np.max(np.abs(compiled.final_q - want.final_q)) <= 1e-9
    # and it is another decoding than the paper's: the same networks end elsewhere
    paper = BatchedBackend(robot).run_rules(w_in, w_out, trials, rules.replace(full_step_at=1.0))
    assert np.max(np.abs(paper.final_q - want.final_q)) > 1e-3


def test_networks_record_and_replay_it(tmp_path: Path, robot: ok.Oscar6) -> None:
    w_in, w_out = moving_networks(np.random.default_rng(6), 1)
    base = ControllerNetwork.from_matrices(w_in[0], w_out[0], "primary", {"mode": "hand"})
    fast = ControllerNetwork.from_matrices(
        w_in[0], w_out[0], "primary", {"mode": "hand", "full_step_at": 0.75}
    )
    assert base.rules.full_step_at == 1.0
    assert network_digest(base) != network_digest(fast)
    loaded = ControllerNetwork.load(fast.save(tmp_path / "fast.npz"))
    assert loaded.rules.full_step_at == 0.75
    trial = protocol_trials(robot, 4)[0][0]
    task = ok.ReachTask(robot, ok.paper_scenes()[trial.placement], rules=loaded.rules)
    ep = task.rollout(loaded, trial.start_q, trial.target)
    assert ep.rules.full_step_at == 0.75
    steps = np.degrees(np.abs(np.diff(ep.q[:, list(robot.controlled)], axis=0)))
    assert np.all(steps <= 5.0 + 1e-9)
    # the batched back-end replays it under the same rules
    batch = TrialBatch.from_trials([trial])
    r = BatchedBackend(robot).run_rules(loaded.w_in[None], loaded.w_out[None], batch, loaded.rules)
    assert int(r.moves[0]) == ep.moves
    assert np.max(np.abs(r.final_q[0] - ep.q[-1])) <= 1e-9
