"""The test protocol: trial set, determinism, reports, both modes, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

import oscar_kit as ok
from baselines import DLSController
from oscar_kit.errors import ControllerError, InvalidPlacement, UnknownMode
from oscar_kit.evaluation import protocol_trials


def test_trial_set(robot) -> None:
    trials, skipped = protocol_trials(robot, seed=0)
    assert len(trials) + skipped == 50 * 12
    pairs = {(t.target_index, t.placement) for t in trials}
    assert len(pairs) == len(trials)
    for t in trials[:100]:
        assert ok.paper_scene(t.placement).obstacle_distance(t.target) >= 0.07
    again, _ = protocol_trials(robot, seed=0)
    assert all(np.array_equal(a.start_q, b.start_q) for a, b in zip(trials, again, strict=True))
    other, _ = protocol_trials(robot, seed=1)
    assert not np.array_equal(trials[0].start_q, other[0].start_q)
    # A trial's start does not depend on which other placements are evaluated.
    subset, _ = protocol_trials(robot, seed=0, placements=[5])
    by_key = {(t.target_index, t.placement): t.start_q for t in trials}
    for t in subset:
        np.testing.assert_array_equal(t.start_q, by_key[(t.target_index, 5)])


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_same_seed_same_numbers_both_modes(robot, mode) -> None:
    kwargs = dict(mode=mode, seed=3, robot=robot, placements=[1, 7], keep_episodes=True)
    a = ok.evaluate(DLSController(robot), **kwargs)
    b = ok.evaluate(DLSController(robot), **kwargs)
    da, db = a.to_dict(), b.to_dict()
    da.pop("wall_time_s"), db.pop("wall_time_s")
    assert da == db
    assert a.n_trials == len(a.episodes) > 80
    assert all(e.mode == mode for e in a.episodes)
    dist = np.array([e.final_distance_cm for e in a.episodes])
    assert a.mean_final_distance_cm == pytest.approx(dist.mean())
    assert a.pct_within_10cm == pytest.approx(100 * np.mean(dist < 10))
    assert a.pct_collision == pytest.approx(100 * np.mean([e.collided for e in a.episodes]))
    total = a.pct_stopped + a.pct_max_moves + a.pct_collision + a.pct_illegal
    assert total == pytest.approx(100.0)
    json.dumps(a.to_dict())  # JSON-serialisable


def test_full_arm_collides_at_least_as_often_as_hand(robot) -> None:
    hand = ok.evaluate(DLSController(robot), mode="hand", seed=0, robot=robot, placements=[0, 2, 3])
    full = ok.evaluate(
        DLSController(robot), mode="full_arm", seed=0, robot=robot, placements=[0, 2, 3]
    )
    assert full.n_trials == hand.n_trials
    assert full.pct_collision >= hand.pct_collision


def test_bad_input(robot) -> None:
    with pytest.raises(UnknownMode):
        ok.evaluate(DLSController(robot), mode="arm", robot=robot)  # type: ignore[arg-type]
    with pytest.raises(InvalidPlacement):
        ok.evaluate(DLSController(robot), robot=robot, placements=[12])
    with pytest.raises(ControllerError, match="finite"):
        ok.evaluate(lambda obs: ok.Action(np.full(3, np.nan)), robot=robot, placements=[0])
