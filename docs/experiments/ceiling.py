"""How near any controller can end, collision-free: the ceiling of the protocol's numbers.

For each protocol trial it searches the ball of 10 cm around the target for a hand position
whose arm configuration (any inverse-kinematics solution of joints 1-3 within their limits,
wrist joints as at the start) touches nothing under the trial's collision mode, and reports
the share of trials with such a configuration at the target itself, within 1 cm and within
10 cm. No controller can end a trial within 10 cm without a collision where there is none, so
the share within 10 cm is an upper bound on "within 10 cm, collision-free" (whether a path
reaches it within the 40 moves is the planner's question: ``docs/planner.md``).

The ball is searched as the planner baseline searches it when the target itself is blocked
(``baselines.planner.free_goals``): on shells of radius 0.5, 1, 2, ..., 10 cm, ``--directions``
points each (a Fibonacci sphere), stopping at the first shell with a free configuration.

Usage: ``python docs/experiments/ceiling.py [--mode full_arm] [--scenes paper|mixed-v1]
[--protocol test|validation] [--json FILE]`` (about 1 min).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np

import oscar_kit as ok
from baselines.planner import DIRECTIONS_PER_SHELL, free_goals, sphere_directions
from oscar_kit.evaluation import protocol_trials, validation_targets
from oscar_kit.ik import ElbowArmIK
from oscar_kit.scene import paper_scene
from oscar_kit.scene_gen import load_benchmark


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", default="full_arm", choices=("full_arm", "hand"))
    parser.add_argument("--scenes", default="paper", help="'paper' or a benchmark name")
    parser.add_argument("--protocol", default="test", choices=("test", "validation"))
    parser.add_argument("--directions", type=int, default=DIRECTIONS_PER_SHELL)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="also write the result here")
    args = parser.parse_args()
    robot = ok.Oscar6()
    ik = ElbowArmIK(robot)
    if args.scenes == "paper":
        scenes = [paper_scene(k) for k in range(12)]
        targets = None if args.protocol == "test" else validation_targets()
    else:
        bench = load_benchmark(args.scenes)
        scenes = list(bench.test if args.protocol == "test" else bench.train)
        targets = None if args.protocol == "test" else validation_targets()
    trials, _ = protocol_trials(robot, args.seed, targets, scenes=scenes)
    checkers = [ok.CollisionChecker(robot, s, mode=args.mode) for s in scenes]
    directions = sphere_directions(args.directions)
    nearest = np.array(
        [
            free_goals(
                robot, checkers[t.placement], t.target, t.start_q, directions=directions, ik=ik
            )[1]
            for t in trials
        ]
    )
    blocked = Counter(t.placement for t, d in zip(trials, nearest, strict=True) if d > 0.0)
    result = {
        "mode": args.mode,
        "scenes": args.scenes,
        "protocol": args.protocol,
        "n_trials": len(trials),
        "directions_per_shell": args.directions,
        "pct_free_at_target": float(100 * np.mean(nearest == 0.0)),
        "pct_free_within_1cm": float(100 * np.mean(nearest <= 0.01)),
        "pct_free_within_10cm": float(100 * np.mean(nearest <= 0.10)),
        "pct_none_within_10cm": float(100 * np.mean(np.isinf(nearest))),
        "trials_blocked_at_target_by_placement": dict(sorted(blocked.items())),
        "nearest_free_cm_where_blocked": sorted(
            round(float(100 * d), 1) for d in nearest if 0.0 < d <= 0.10
        ),
    }
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
