"""The batched test protocol gives the serial ``evaluate`` report: the same counts and
percentages, and distances equal to rounding (hand mode runs the fused compiled loop, whose
forward pass rounds differently from numpy's)."""

from __future__ import annotations

import pytest

import oscar_kit as ok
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
def test_two_stage_report_equals_serial(robot, mode) -> None:
    primary, secondary = ok.load_pretrained("primary", mode), ok.load_pretrained("secondary", mode)
    # In both modes a pair whose stages decode their magnitudes differently.
    assert (primary.rules.full_step_at, secondary.rules.full_step_at) == (0.8, 1.0)
    fast = evaluate_networks(primary, secondary, mode=mode, robot=robot)
    slow = ok.evaluate(pretrained_two_stage(mode), mode=mode, robot=robot, max_moves=80)
    _compare(fast, slow)
