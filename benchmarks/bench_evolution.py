"""Wall time and memory of one paper primary run (200 generations) per rollout back-end.

Run: ``python benchmarks/bench_evolution.py [--mode hand|full_arm] [--workers N]
[--generations G]``. Prints the wall time of the evolution loop (without the final protocol
evaluation) and the resident memory of this process every 20 generations, so a leak shows as
growth; a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def rss_mb() -> float:
    """Resident set size of this process [MB] (Linux)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--mode", default="hand")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--generations", type=int, default=200)
    parser.add_argument("--seed", type=int, default=2)
    args = parser.parse_args()

    from oscar_kit.evolution import EvolutionConfig, EvolutionRun

    config = EvolutionConfig(
        generations=args.generations,
        seed=args.seed,
        mode=args.mode,
        workers=args.workers,
        final_protocol=False,
    )
    samples: list[tuple[int, float]] = []

    def record(row: dict[str, float]) -> None:
        if int(row["generation"]) % 20 == 0 or int(row["generation"]) == args.generations - 1:
            samples.append((int(row["generation"]), rss_mb()))

    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        result = EvolutionRun(config, out, progress=False).run(callbacks=[record])
        wall = time.perf_counter() - start
    print(
        json.dumps(
            {
                "mode": args.mode,
                "workers": args.workers,
                "generations": args.generations,
                "wall_time_s": round(wall, 2),
                "best_so_far_mean_distance_cm": result.history[-1]["best_so_far_mean_distance_cm"],
                "rss_mb_by_generation": {g: round(m, 1) for g, m in samples},
                "peak_rss_mb": round(max(m for _, m in samples), 1),
            }
        )
    )


if __name__ == "__main__":
    main()
