"""Per-call cost of the OSCAR-6 world queries (FK, Jacobian, collisions, sensors).

Run: ``python benchmarks/bench_world.py [--json]``. Each query is timed on a fixed set of
seeded random configurations (joints 1-3 within limits, as in the reach task) that alternate,
so no call hits the kinematics cache; the figure is the median over repeated runs [us/call].
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import numpy as np

import oscar_kit as ok


def per_call_us(fn: Callable[[np.ndarray], object], configs: np.ndarray, repeats: int) -> float:
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        for q in configs:
            fn(q)
        runs.append((time.perf_counter() - start) / len(configs) * 1e6)
    return statistics.median(runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--n", type=int, default=2000, help="configurations per run")
    parser.add_argument("--repeats", type=int, default=7, help="runs; the median is reported")
    args = parser.parse_args()

    robot = ok.Oscar6()
    rng = np.random.default_rng(0)
    configs = np.zeros((args.n, robot.nq))
    configs[:, :3] = rng.uniform(robot.lower[:3], robot.upper[:3], size=(args.n, 3))
    scene = ok.paper_scene(2)
    hand = ok.CollisionChecker(robot, scene, mode="hand")
    full = ok.CollisionChecker(robot, scene, mode="full_arm")

    def fk(q: np.ndarray) -> object:
        return robot.update(q)

    cases: dict[str, Callable[[np.ndarray], object]] = {
        "fk_all_frames": fk,
        "hand_position": robot.hand_position,
        "hand_jacobian": robot.hand_jacobian,
        "in_collision_hand": hand.in_collision,
        "in_collision_full_arm": full.in_collision,
        "check_full_arm": full.check,
        "sensors_6": hand.proximity_cm,
        "min_distance_full_arm": full.min_distance,
    }
    results = {name: per_call_us(fn, configs, args.repeats) for name, fn in cases.items()}
    if args.json:
        print(json.dumps({"unit": "us_per_call", "n": args.n, "repeats": args.repeats, **results}))
    else:
        print(f"median of {args.repeats} runs x {args.n} configurations [us/call]")
        for name, us in results.items():
            print(f"  {name:24s} {us:9.2f}")


if __name__ == "__main__":
    main()
