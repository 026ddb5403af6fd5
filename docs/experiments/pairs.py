"""Primary + secondary pairs on the validation and test protocols, e.g. a 10 cm secondary behind
a 20 cm primary.

A secondary may read its primary's sensors at a shorter range
(``oscar_kit.world.layout.SensorLayout.shortens``): the pair then runs the primary at its own
range and the secondary at its own, as ``oscar_kit.controller.TwoStageController`` does. This
script scores each pair given as ``PRIMARY.npz:SECONDARY.npz`` on both protocols: the pair's
share within 10 cm, within 1 cm and of collisions after both stages; the primary's share within
10 cm alone and its collisions; and the pair's mean distance where the primary ended within 10 cm
(the paper's about 1 cm; ``oscar_kit.rollout.evaluate.two_stage_precision``); and where the
secondary's own collisions happen: the share of trials it took over 10 cm or more from the
target, the share in which it collided, and the median distance at which it took over in
those (the pair's stages as the protocol runs them). The validation
protocol (1,153 trials on the first 100 training targets) is the one to choose on; the test
protocol (587 trials) only reports.

Run: ``python docs/experiments/pairs.py P.npz:S.npz [P.npz:S.npz ...]`` (about 10 s a pair in
full-arm mode; ``docs/sensor_layouts.md``). Prints one JSON object per pair.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

import oscar_kit as ok
from oscar_kit.evaluation import protocol_trials, validation_targets
from oscar_kit.reach.rules import replay_rules
from oscar_kit.robot import Oscar6
from oscar_kit.rollout import BatchedBackend, TrialBatch
from oscar_kit.rollout.base import CODE_COLLISION
from oscar_kit.rollout.evaluate import _two_stage, evaluate_networks, two_stage_precision


def _stages(
    primary: ok.ControllerNetwork, secondary: ok.ControllerNetwork, robot: Oscar6, targets: object
) -> dict[str, float]:
    """Where the secondary takes over and where it collides (the protocol's own two stages)."""
    trials, _ = protocol_trials(robot, 0, targets)
    rules = replay_rules(primary, None, None, None, None, None)
    both = _two_stage(
        BatchedBackend(robot), primary, secondary, TrialBatch.from_trials(trials), rules
    )
    far = both.handed_over & (both.primary.final_distance_cm >= 10.0)
    hit = both.handed_over & (both.secondary.outcome == CODE_COLLISION)
    start = both.primary.final_distance_cm[hit]
    return {
        "pct_handed_over_10cm_or_more_away": float(100.0 * far.mean()),
        "pct_secondary_collision": float(100.0 * hit.mean()),
        "median_cm_at_handover_where_secondary_collided": float(np.median(start))
        if hit.any()
        else float("nan"),
    }


def score(primary: ok.ControllerNetwork, secondary: ok.ControllerNetwork) -> dict[str, Any]:
    """The pair's numbers on the validation and the test protocols (module docstring)."""
    robot = Oscar6()
    out: dict[str, Any] = {
        "primary_sensors": primary.layout.name,
        "secondary_sensors": secondary.layout.name,
    }
    for protocol, targets in (("validation", validation_targets()), ("test", None)):
        alone = evaluate_networks(primary, robot=robot, targets=targets)
        pair = evaluate_networks(primary, secondary, robot=robot, targets=targets)
        near = two_stage_precision(primary, secondary, robot=robot, targets=targets)
        out[protocol] = {
            "primary_pct_within_10cm": alone.pct_within_10cm,
            "primary_pct_collision": alone.pct_collision,
            "pair_pct_within_10cm": pair.pct_within_10cm,
            "pair_pct_within_1cm": pair.pct_within_1cm,
            "pair_pct_collision": pair.pct_collision,
            "cm_where_primary_within_10cm": near[
                "mean_final_distance_cm_where_primary_within_10cm"
            ],
            **_stages(primary, secondary, robot, targets),
        }
    return out


def main(pairs: list[str]) -> None:
    for pair in pairs:
        primary_path, _, secondary_path = pair.partition(":")
        row = score(
            ok.ControllerNetwork.load(primary_path), ok.ControllerNetwork.load(secondary_path)
        )
        print(json.dumps({"primary": primary_path, "secondary": secondary_path, **row}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
