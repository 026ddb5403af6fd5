"""Where a 200-generation paper primary run's wall time goes: drawing trials, rollouts,
SANE's tell, the per-generation test.

Run: ``python benchmarks/evolution_profile.py MODE WORKERS`` (MODE ``hand`` or
``full_arm``). Prints one JSON object: the total wall time [s], the time of each part, and
the run's best-so-far at generation 200 (the same for every worker count).
"""

from __future__ import annotations

import collections
import json
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

import oscar_kit.evolution.run as run_module
from oscar_kit.evolution import EvolutionConfig, EvolutionRun


def main(mode: str, workers: int) -> dict[str, Any]:
    spent: dict[str, float] = collections.defaultdict(float)

    def timed(name: str, function: Callable[..., Any]) -> Callable[..., Any]:
        def inner(*args: Any, **kwargs: Any) -> Any:
            started = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - started

        return inner

    run_module.training_trials = timed("draw_training_trials_s", run_module.training_trials)
    config = EvolutionConfig(
        generations=200,
        seed=2,
        mode=mode,  # type: ignore[arg-type]
        workers=workers,
        final_protocol=False,
        checkpoint_every=200,
    )
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        run = EvolutionRun(config, f"{tmp}/run", progress=False)
        run.evaluate_generation = timed("training_s", run.evaluate_generation)  # type: ignore[method-assign]
        run.runner.run_matrices = timed("rollouts_in_this_process_s", run.runner.run_matrices)  # type: ignore[method-assign]
        run.test_and_validate = timed("test_s", run.test_and_validate)  # type: ignore[method-assign]
        run.sane.tell = timed("sane_tell_s", run.sane.tell)  # type: ignore[method-assign]
        result = run.run()
        total = time.perf_counter() - started
    return {
        "mode": mode,
        "workers": workers,
        "total_s": total,
        **dict(spent),
        "best_so_far_cm": result.history[-1]["best_so_far_mean_distance_cm"],
    }


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], int(sys.argv[2]))))
