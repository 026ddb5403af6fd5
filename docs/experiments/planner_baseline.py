"""The planner baseline on the test protocol, with the planner's own numbers.

Run: ``python docs/experiments/planner_baseline.py [--mode full_arm] [--scenes paper|mixed-v1]
[--near-cm 10] [--seed 0] [--json FILE]`` (about 3 min on one core). Prints one JSON object: the
protocol report of the planner and of DLS on the same trials, and the planner's success rate,
the share of trials whose target no collision-free configuration reaches (the planner then
plans to the nearest free one within ``--near-cm``; ``--near-cm 0``: it stays at its start),
the share with no free configuration within that distance, how often it planned again (a path
longer than the trial's 40 moves, or one whose moves the task's own check refused), its
planning time per trial and its path length.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

import oscar_kit as ok
from baselines import DLSController
from baselines.planner import PlannerController
from oscar_kit.scene_gen import load_benchmark


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", default="full_arm")
    parser.add_argument("--scenes", default="paper", help="'paper' or a benchmark's name")
    parser.add_argument("--near-cm", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="also write the result here")
    args = parser.parse_args()
    robot = ok.Oscar6()
    scenes = None if args.scenes == "paper" else load_benchmark(args.scenes).test
    planner = PlannerController(robot, seed=args.seed, near_cm=args.near_cm)
    report = ok.evaluate(planner, mode=args.mode, seed=args.seed, robot=robot, scenes=scenes)
    dls = ok.evaluate(
        DLSController(robot), mode=args.mode, seed=args.seed, robot=robot, scenes=scenes
    )
    h = planner.history
    solved = np.array([r["solved"] for r in h], dtype=bool)
    keep = ("n_trials", "mean_final_distance_cm", "pct_within_10cm", "pct_within_1cm")
    keep += ("pct_collision", "pct_illegal", "mean_moves", "wall_time_s")
    text = json.dumps(
        {
            "mode": args.mode,
            "scenes": args.scenes,
            "near_cm": args.near_cm,
            "planner": {k: report.to_dict()[k] for k in keep},
            "dls": {k: dls.to_dict()[k] for k in keep},
            "planner_own": {
                "pct_solved": float(100 * solved.mean()),
                "pct_target_blocked": float(
                    100 * np.mean([r["goal_distance_cm"] > 0.0 for r in h])
                ),
                "pct_no_free_goal": float(100 * np.mean([r["no_goal"] for r in h])),
                "pct_timeout": float(
                    100 * np.mean([not r["solved"] and not r["no_goal"] for r in h])
                ),
                "goal_distance_cm_where_blocked": sorted(
                    r["goal_distance_cm"]
                    for r in h
                    if r["goal_distance_cm"] > 0.0 and math.isfinite(r["goal_distance_cm"])
                ),
                "mean_attempts": float(np.mean([r["attempts"] for r in h])),
                "pct_replanned": float(100 * np.mean([r["attempts"] > 1 for r in h])),
                "pct_a_path_rejected_by_the_tasks_check": float(
                    100 * np.mean([r["rejected"] > 0 for r in h])
                ),
                "pct_solved_longer_than_the_trial": float(
                    100 * np.mean([r["solved"] and r["moves"] > 40 for r in h])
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
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
