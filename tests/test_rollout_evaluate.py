"""The batched test protocol gives the serial ``evaluate`` report: the same counts and
percentages, and distances equal to rounding (hand mode runs the fused compiled loop, whose
forward pass rounds differently from numpy's)."""

from __future__ import annotations

import numpy as np
import pytest

import oscar_kit as ok
from oscar_kit.controller import TwoStageController
from oscar_kit.pretrained import pretrained_two_stage
from oscar_kit.rollout.evaluate import evaluate_networks


def _close(a, b, where: str) -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            _close(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and not where.split(".")[-1].startswith(("pct_", "n_")):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-9), where
    else:
        assert a == b, where  # counts, shares of trials, names


def _compare(fast, slow) -> None:
    a, b = fast.to_dict(), slow.to_dict()
    for report in (a, b):
        report.pop("wall_time_s")
        report.pop("controller")
    _close(a, b, "report")


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_primary_report_equals_serial(robot, mode) -> None:
    net = ok.load_pretrained("primary", mode)
    _compare(
        evaluate_networks(net, mode=mode, robot=robot), ok.evaluate(net, mode=mode, robot=robot)
    )


def test_a_noisy_report_equals_serial(robot) -> None:
    """Under sensor noise too: a trial meets the same noise whichever path runs it (its key is
    its start, target and scene's geometry, not the scene's index in a world)."""
    net = ok.load_pretrained("primary", "hand")
    noisy = net.rules.sensors.replace(noise_cm=1.0, dropout=0.05, seed=11)
    slow = ok.evaluate(net, robot=robot, sensors=noisy)
    _compare(evaluate_networks(net, robot=robot, rules=net.rules.replace(sensors=noisy)), slow)
    assert slow.pct_within_10cm < ok.evaluate(net, robot=robot).pct_within_10cm


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_a_noisy_two_stage_report_equals_serial(robot, mode) -> None:
    """Under sensor noise the pair is one trial on both paths: the batched secondary stage
    reads on in the noise of its pair's trial (both stages' moves), as the one-arm
    TwoStageController does; it read noise of its own before, and collided 1.9 points more
    (hand mode, this noise)."""
    primary, secondary = ok.load_pretrained("primary", mode), ok.load_pretrained("secondary", mode)
    noisy = primary.rules.sensors.replace(noise_cm=1.0, dropout=0.05, seed=11)
    targets = ok.paper_targets().test[:10]
    fast = evaluate_networks(
        primary, secondary, robot=robot, targets=targets, rules=primary.rules.replace(sensors=noisy)
    )
    slow = ok.evaluate(
        pretrained_two_stage(mode), robot=robot, targets=targets, max_moves=80, sensors=noisy
    )
    _compare(fast, slow)
    clean = evaluate_networks(primary, secondary, robot=robot, targets=targets)
    assert fast.mean_final_distance_cm != pytest.approx(clean.mean_final_distance_cm, 1e-6)


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_a_gated_two_stage_report_equals_serial(robot, mode) -> None:
    """With a hand-over gate the secondary stays out of the trials the primary ended that far
    away, on both paths; those trials end where the primary ended."""
    from oscar_kit.evaluation import protocol_trials
    from oscar_kit.rollout import BatchedBackend, TrialBatch
    from oscar_kit.rollout.evaluate import _two_stage

    primary, secondary = ok.load_pretrained("primary", mode), ok.load_pretrained("secondary", mode)
    targets = ok.paper_targets().test[:12]
    gate = 15.0
    fast = evaluate_networks(
        primary, secondary, robot=robot, targets=targets, handover_within_cm=gate
    )
    pair = pretrained_two_stage(mode, handover_within_cm=gate)
    slow = ok.evaluate(pair, robot=robot, targets=targets, max_moves=80)
    _compare(fast, slow)
    trials, _ = protocol_trials(robot, 0, targets)
    both = _two_stage(
        BatchedBackend(robot), primary, secondary, TrialBatch.from_trials(trials), primary.rules
    )
    far = both.handed_over & (both.primary.final_distance_cm >= gate)
    assert far.any()  # the gate has trials to keep the secondary out of
    final = np.where(far, both.primary.final_distance_cm, both.secondary.final_distance_cm)
    assert fast.mean_final_distance_cm == pytest.approx(final.mean(), rel=1e-12)
    ungated = evaluate_networks(primary, secondary, robot=robot, targets=targets)
    assert fast.mean_final_distance_cm != pytest.approx(ungated.mean_final_distance_cm)
    for bad in (0.0, -3.0, float("nan"), "10", True):
        with pytest.raises(ok.OscarError, match="handover_within_cm"):
            TwoStageController(primary, secondary, handover_within_cm=bad)


def test_a_noisy_secondary_stage_is_the_same_on_every_backend(robot) -> None:
    """The serial back-end (one ReachTask.rollout a trial) continues the noise stream as the
    lock-step one does, bit for bit without the fused forward pass."""
    from oscar_kit.evaluation import protocol_trials
    from oscar_kit.rollout import BatchedBackend, SerialBackend, TrialBatch, run_secondary

    primary, secondary = ok.load_pretrained("primary"), ok.load_pretrained("secondary")
    noisy = primary.rules.sensors.replace(noise_cm=1.5, dropout=0.1, seed=2)
    trials, _ = protocol_trials(robot, 0, ok.paper_targets().test[:3])
    batch = TrialBatch.from_trials(trials)
    rules = secondary.rules.replace(sensors=noisy, full_step_at=1.0)
    first = primary.rules.replace(sensors=noisy)
    runs = [
        run_secondary(
            b, primary, secondary.w_in, secondary.w_out, batch, rules, primary_rules=first
        )
        for b in (SerialBackend(robot), BatchedBackend(robot, fused=False))
    ]
    for name in ("outcome", "score", "final_distance_cm", "moves", "final_q"):
        a, b = (getattr(r.secondary, name) for r in runs)
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert runs[0].handed_over.any()


def test_noise_streams_continue_across_batches() -> None:
    """A trial batch's noise stream survives take, repeat, concatenate and continued; a
    continued stream reads on where the moves left it, and too few observations left is an
    error, not a silent wrap."""
    from oscar_kit.rollout import TrialBatch
    from oscar_kit.world.layout import PAPER_LAYOUT, NoiseStream, TrialNoise

    q = np.zeros((3, 6))
    batch = TrialBatch(np.arange(3), q, np.ones((3, 3))).as_trials_of(80)
    assert batch.noise is not None and batch.noise.moves.tolist() == [80] * 3
    on = batch.continued(q + 0.1, [40, 7, 0])
    assert on.noise is not None and on.noise.offset.tolist() == [40, 7, 0]
    np.testing.assert_array_equal(on.noise.start_q, q)  # keyed on the pair's start
    both = TrialBatch.concatenate([on.take([2, 0]), on.repeat(2)])
    assert both.noise is not None and both.noise.offset.tolist() == [0, 40, 40, 40, 7, 7, 0, 0]
    with pytest.raises(ok.errors.InvalidArgument, match="every batch"):
        TrialBatch.concatenate([on, TrialBatch(np.arange(3), q, np.ones((3, 3)))])
    layout = PAPER_LAYOUT.replace(noise_cm=1.0, dropout=0.2, seed=3)
    keys = [[3, 1, 2], [3, 4, 5]]
    whole = TrialNoise.draw(layout, keys, 81)
    part = TrialNoise.draw(layout, keys, 41, NoiseStream(np.zeros((2, 6)), [40, 13], [80, 80]))
    np.testing.assert_array_equal(part.noise_cm[0], whole.noise_cm[0, 40:])
    np.testing.assert_array_equal(part.missed[1], whole.missed[1, 13:54])
    with pytest.raises(ok.errors.InvalidArgument, match="do not fit"):
        TrialNoise.draw(layout, keys, 41, NoiseStream(np.zeros((2, 6)), [41, 0], [80, 80]))
    with pytest.raises(ok.errors.InvalidArgument, match=r"\[0, moves\]"):
        NoiseStream(np.zeros((1, 6)), [81], [80])


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_two_stage_report_equals_serial(robot, mode) -> None:
    primary, secondary = ok.load_pretrained("primary", mode), ok.load_pretrained("secondary", mode)
    # In both modes a pair whose stages decode their magnitudes differently.
    assert (primary.rules.full_step_at, secondary.rules.full_step_at) == (0.8, 1.0)
    fast = evaluate_networks(primary, secondary, mode=mode, robot=robot)
    slow = ok.evaluate(pretrained_two_stage(mode), mode=mode, robot=robot, max_moves=80)
    _compare(fast, slow)
