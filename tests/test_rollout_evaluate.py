"""The batched test protocol gives the serial ``evaluate`` report."""

from __future__ import annotations

import pytest

import oscar_kit as ok
from oscar_kit.pretrained import pretrained_two_stage
from oscar_kit.rollout.evaluate import evaluate_networks


def _compare(fast, slow) -> None:
    a, b = fast.to_dict(), slow.to_dict()
    for report in (a, b):
        report.pop("wall_time_s")
        report.pop("controller")
    assert a.pop("mean_score") == pytest.approx(b.pop("mean_score"), abs=1e-12)
    assert a == b


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_primary_report_equals_serial(robot, mode) -> None:
    net = ok.load_pretrained("primary", mode)
    _compare(
        evaluate_networks(net, mode=mode, robot=robot), ok.evaluate(net, mode=mode, robot=robot)
    )


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_two_stage_report_equals_serial(robot, mode) -> None:
    primary, secondary = ok.load_pretrained("primary", mode), ok.load_pretrained("secondary", mode)
    fast = evaluate_networks(primary, secondary, mode=mode, robot=robot)
    slow = ok.evaluate(pretrained_two_stage(mode), mode=mode, robot=robot, max_moves=80)
    _compare(fast, slow)
