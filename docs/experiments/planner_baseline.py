"""The planner baseline on the test protocol, with the planner's own numbers.

Run: ``python docs/experiments/planner_baseline.py [--mode full_arm] [--seed 0]`` (about 5 min
on one core). Prints one JSON object: the protocol report of the planner and of DLS on the same
trials, and the planner's success rate, the share of trials with no collision-free goal
configuration, its planning time per trial and its path length.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import oscar_kit as ok
from baselines import DLSController
from baselines.planner import PlannerController


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", default="full_arm")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    robot = ok.Oscar6()
    planner = PlannerController(robot, seed=args.seed)
    report = ok.evaluate(planner, mode=args.mode, seed=args.seed, robot=robot)
    dls = ok.evaluate(DLSController(robot), mode=args.mode, seed=args.seed, robot=robot)
    h = planner.history
    solved = np.array([r["solved"] for r in h], dtype=bool)
    keep = ("n_trials", "mean_final_distance_cm", "pct_within_10cm", "pct_within_1cm")
    keep += ("pct_collision", "pct_illegal", "mean_moves", "wall_time_s")
    print(
        json.dumps(
            {
                "mode": args.mode,
                "planner": {k: report.to_dict()[k] for k in keep},
                "dls": {k: dls.to_dict()[k] for k in keep},
                "planner_own": {
                    "pct_solved": float(100 * solved.mean()),
                    "pct_no_free_goal": float(100 * np.mean([r["no_goal"] for r in h])),
                    "pct_timeout": float(
                        100 * np.mean([not r["solved"] and not r["no_goal"] for r in h])
                    ),
                    "mean_planning_time_s": float(np.mean([r["planning_time_s"] for r in h])),
                    "max_planning_time_s": float(np.max([r["planning_time_s"] for r in h])),
                    "mean_path_length_rad_solved": float(
                        np.mean([r["path_length_rad"] for r in h if r["solved"]])
                    ),
                    "mean_moves_solved": float(np.mean([r["moves"] for r in h if r["solved"]])),
                },
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
