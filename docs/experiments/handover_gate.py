"""A hand-over gate for two-stage pairs: the secondary takes over only where the primary ended
within ``G`` cm of the target (``TwoStageController(..., handover_within_cm=G)``,
``evaluate_networks(..., handover_within_cm=G)``; *beyond the paper*, whose secondary takes
over wherever the primary stopped).

The secondary's 1° moves collide most where it takes over far from the target
(``docs/experiments/pairs.py``). This script runs each pair's two stages once, as the protocol
runs them (``oscar_kit.rollout.evaluate._two_stage``), and scores, trial by trial, the pair with
each gate: a trial whose primary ended ``G`` cm or more away keeps the primary's end, the others
the secondary's. ``G = inf`` is the pair as it is. The script checks the ungated pair and the
30 cm gate against the protocol's own numbers (``evaluate_networks``, with and without
``handover_within_cm``).

Run: ``python docs/experiments/handover_gate.py P.npz:S.npz [P.npz:S.npz ...]`` (about 10 s a
pair in full-arm mode). Prints one JSON object: per pair, per protocol, per gate, the share of
trials within 10 cm, within 1 cm and of collisions; then the mean over the pairs.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import numpy as np

import oscar_kit as ok
from oscar_kit.evaluation import protocol_trials, validation_targets
from oscar_kit.reach.rules import replay_rules
from oscar_kit.robot import Oscar6
from oscar_kit.rollout import BatchedBackend, TrialBatch
from oscar_kit.rollout.base import CODE_COLLISION
from oscar_kit.rollout.evaluate import _two_stage, evaluate_networks

GATES_CM = (10.0, 12.5, 15.0, 20.0, 30.0, math.inf)


def gated(
    primary: ok.ControllerNetwork, secondary: ok.ControllerNetwork, robot: Oscar6, targets: Any
) -> dict[str, dict[str, float]]:
    """Per gate, the pair's share within 10 cm, within 1 cm and of collisions [%]."""
    trials, _ = protocol_trials(robot, 0, targets)
    rules = replay_rules(primary, None, None, None, None, None)
    both = _two_stage(
        BatchedBackend(robot), primary, secondary, TrialBatch.from_trials(trials), rules
    )
    first, second = both.primary, both.secondary
    out = {}
    for gate in GATES_CM:
        takes = both.handed_over & (first.final_distance_cm < gate)
        final = np.where(takes, second.final_distance_cm, first.final_distance_cm)
        hit = np.where(takes, second.outcome, first.outcome) == CODE_COLLISION
        out[str(gate)] = {
            "pct_within_10cm": float(100 * np.mean(final < 10.0)),
            "pct_within_1cm": float(100 * np.mean(final < 1.0)),
            "pct_collision": float(100 * np.mean(hit)),
            "pct_secondary_runs": float(100 * np.mean(takes)),
        }
    for gate in (math.inf, 30.0):
        pair = evaluate_networks(
            primary,
            secondary,
            robot=robot,
            targets=targets,
            handover_within_cm=None if math.isinf(gate) else gate,
        )
        mine = out[str(gate)]
        for key in ("pct_within_10cm", "pct_within_1cm", "pct_collision"):
            if not math.isclose(mine[key], getattr(pair, key), abs_tol=1e-9):
                raise SystemExit(
                    f"gate {gate}: the pair's {key} is {mine[key]} here, "
                    f"{getattr(pair, key)} by the protocol"
                )
    return out


def main(pairs: list[str]) -> None:
    robot = Oscar6()
    result: dict[str, Any] = {"gates_cm": [str(g) for g in GATES_CM], "pairs": {}}
    for item in pairs:
        p, _, s = item.partition(":")
        primary, secondary = ok.ControllerNetwork.load(p), ok.ControllerNetwork.load(s)
        result["pairs"][item] = {
            protocol: gated(primary, secondary, robot, targets)
            for protocol, targets in (("validation", validation_targets()), ("test", None))
        }
    mean: dict[str, Any] = {}
    for protocol in ("validation", "test"):
        mean[protocol] = {}
        for gate in result["gates_cm"]:
            rows = [r[protocol][gate] for r in result["pairs"].values()]
            mean[protocol][gate] = {
                k: [float(np.mean([r[k] for r in rows])), float(np.std([r[k] for r in rows]))]
                for k in rows[0]
            }
    result["mean_std"] = mean
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
