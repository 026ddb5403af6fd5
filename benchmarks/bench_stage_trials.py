"""CPU time to draw one generation's trials of the CMA-ES stages (the polish and the reflex of
the ``default`` recipe, hand mode, and the polish with 40% long turns, ``polish_far=0.4``),
and the reflex's box test per trial against the one-trial
:func:`~oscar_kit.evolution.trials.box_in_the_way`, side by side in one run.

Run: ``python benchmarks/bench_stage_trials.py [--generations G]``. A benchmark, not a test:
the main process draws these trials while the workers wait, so they count in a run's wall time.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from collections.abc import Callable

import numpy as np

from oscar_kit.controller import PRIMARY_STEP_DEG
from oscar_kit.evolution import EvolutionRun, box_in_the_way, boxes_in_the_way
from oscar_kit.evolution.polish import polish_trials
from oscar_kit.evolution.reflex import Reflex
from oscar_kit.pretrained import load_pretrained
from oscar_kit.recipes import recipe_config


def cpu_ms(fn: Callable[[], object], repeats: int) -> float:
    """CPU milliseconds per call of ``fn()`` (after one warm-up call)."""
    fn()
    start = time.process_time()
    for _ in range(repeats):
        fn()
    return 1000.0 * (time.process_time() - start) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--generations", type=int, default=10)
    args = parser.parse_args()
    config = recipe_config("default", seed=0, mode="hand")
    run = EvolutionRun(config, tempfile.mkdtemp(), progress=False)
    reflex = Reflex(config, run.runner, load_pretrained("primary"), run.fitness, run.out_dir)
    n = args.generations
    g = iter(range(10**6))
    polish_ms = cpu_ms(lambda: polish_trials(config, run.runner, next(g)), n)
    far = dataclasses.replace(config, polish_far=0.4)
    far_ms = cpu_ms(lambda: polish_trials(far, run.runner, next(g)), n)
    reflex_ms = cpu_ms(lambda: reflex.trials(next(g)), n)
    pool = reflex.trials(0)
    tasks = [run.runner.task(int(k), PRIMARY_STEP_DEG) for k in pool.placement]
    rows = list(zip(tasks, pool.start_q, pool.target, strict=True))
    single_ms = cpu_ms(lambda: [box_in_the_way(run.runner.robot, *r) for r in rows], n)
    batched_ms = cpu_ms(lambda: boxes_in_the_way(run.runner, pool), n)
    same = np.array_equal(
        boxes_in_the_way(run.runner, pool), [box_in_the_way(run.runner.robot, *r) for r in rows]
    )
    print(f"polish trials ({config.polish_trials}): {polish_ms:.1f} ms CPU per generation")
    print(
        f"polish trials, {far.polish_far:.0%} needing {far.polish_far_moves}+ moves: "
        f"{far_ms:.1f} ms ({far_ms / polish_ms:.1f}x)"
    )
    print(
        f"reflex trials ({config.polish_trials}, {config.reflex_blocked:.0%} with the box in "
        f"the way): {reflex_ms:.1f} ms"
    )
    print(
        f"box test on {len(pool)} trials: one at a time {single_ms:.2f} ms, batched "
        f"{batched_ms:.2f} ms ({single_ms / batched_ms:.1f}x; same decisions: {same})"
    )


if __name__ == "__main__":
    main()
