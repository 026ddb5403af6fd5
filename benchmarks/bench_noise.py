"""CPU time of one reflex generation's candidates with noise-free and with noisy sensors (Gaussian
noise of 1 cm and a 5% dropout, ``reflex_noise_cm`` / ``reflex_dropout``), side by side in one
run, in hand and in full-arm mode: the ``default`` recipe's reflex sizes (32 candidates x 200
trials), from the shipped primary of each mode.

Run: ``python benchmarks/bench_noise.py [--repeats R]``. A benchmark, not a test. Each trial's
noise is drawn once, when it starts (:class:`~oscar_kit.world.layout.TrialNoise`); before that,
with one generator per observation, a full-arm generation under noise took 11.3 s against
1.0 s noise-free on this 2-core machine; the fused hand-mode loop reads noisy sensors too.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time

import numpy as np

from oscar_kit.evolution import EvolutionRun
from oscar_kit.evolution.reflex import Reflex
from oscar_kit.pretrained import load_pretrained
from oscar_kit.recipes import recipe_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    for mode in ("hand", "full_arm"):
        start = load_pretrained("primary", mode)
        cpu: dict[str, float] = {}
        for label, noise in (("noise-free", {}), ("noisy", {"reflex_noise_cm": 1.0})):
            config = dataclasses.replace(
                recipe_config("default", seed=0, mode=mode),
                **noise,
                reflex_dropout=0.05 if noise else 0.0,
            )
            run = EvolutionRun(config, tempfile.mkdtemp(), progress=False)
            reflex = Reflex(config, run.runner, start, run.fitness, run.out_dir)
            rng = np.random.default_rng(0)
            points = reflex.start_point() + 0.5 * rng.normal(
                size=(config.polish_popsize, reflex.start_point().size)
            )
            reflex._evaluate(points[:2], 0)  # compile and warm up
            began = time.process_time()
            for g in range(args.repeats):
                reflex._evaluate(points, g + 1)
            cpu[label] = (time.process_time() - began) / args.repeats
        print(
            f"{mode}: one reflex generation {cpu['noise-free']:.2f} s CPU noise-free, "
            f"{cpu['noisy']:.2f} s noisy ({cpu['noisy'] / cpu['noise-free']:.2f}x)"
        )


if __name__ == "__main__":
    main()
