"""Where networks miss on the validation protocol: within 10 cm, collided, illegal, ended
10-20 cm away, ended 20 cm or more away (and how far those trials started).

Usage: ``python docs/experiments/miss_breakdown.py NET.npz [NET.npz ...]`` (each network is
replayed under its recorded rules; ``docs/recipes.md``).
"""

from __future__ import annotations

import sys

import numpy as np

import oscar_kit as ok
from oscar_kit.evaluation import protocol_trials, validation_targets
from oscar_kit.reach.rules import OUTCOMES
from oscar_kit.rollout import BatchedBackend, TrialBatch


def main(paths: list[str]) -> None:
    robot = ok.Oscar6()
    trials, _ = protocol_trials(robot, 0, validation_targets())
    batch = TrialBatch.from_trials(trials)
    backend = BatchedBackend(robot)
    rows = []
    print("network: within 10 cm, collision, illegal, 10-20 cm, >= 20 cm [%]; median start of")
    print("the >= 20 cm trials and of all trials [cm]")
    for path in paths:
        net = ok.ControllerNetwork.load(path)
        r = backend.run_rules(net.w_in, net.w_out, batch, net.rules)
        d, o = np.asarray(r.final_distance_cm), np.asarray(r.outcome)
        start = np.asarray(r.start_distance_cm)
        hit, illegal = o == OUTCOMES.index("collision"), o == OUTCOMES.index("illegal")
        within = (d < 10.0) & ~hit
        rest = ~within & ~hit & ~illegal
        far = rest & (d >= 20.0)
        row = [
            100 * within.mean(),
            100 * hit.mean(),
            100 * illegal.mean(),
            100 * (rest & (d < 20.0)).mean(),
            100 * far.mean(),
            float(np.median(start[far])) if far.any() else float("nan"),
            float(np.median(start)),
        ]
        rows.append(row)
        print(path, np.round(row, 1))
    print("mean", np.round(np.mean(rows, axis=0), 1))


if __name__ == "__main__":
    main(sys.argv[1:])
