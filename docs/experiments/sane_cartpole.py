"""SANE on SANE's own benchmark: balance attempts on the cart-pole (docs/sane_cartpole.md).

Runs :func:`oscar_kit.cartpole.evolve_balancer` (our HierarchicalSANE with the sizes of
Moriarty & Miikkulainen 1996, Machine Learning 22:11-32) for ``--seeds`` seeds, counts the
balance attempts until a network holds the pole for 120,000 steps, and prints the mean, median,
standard deviation, best and worst attempts, the success rate and the generalization test (how
many of 625 start states the winning network balances for 1,000 steps).

    python docs/experiments/sane_cartpole.py                  # 20 seeds, about 1.5 min
    python docs/experiments/sane_cartpole.py --compare --out /tmp/cartpole.json

``--compare`` also runs the variants used to explain the result: centred starts, the 1996
paper's random network formation, that formation with the 1996 selection settings our code can
express, and random search (a fresh random population every generation, no learning).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from oscar_kit import cartpole as cp
from oscar_kit.network import decode_neurons
from oscar_kit.sane import HierarchicalSANE

MAX_ATTEMPTS = 100_000


@dataclass(frozen=True)
class Run:
    seed: int
    success: bool
    attempts: int
    generations: int
    generalization: int | None


def random_search(seed: int, start: str) -> Run:
    """Draw a fresh first-generation population (SANE's initial distribution) every generation
    until one network balances: what the attempts would be without any learning."""
    sane = HierarchicalSANE(cp.paper_params())
    attempts, g = 0, 0
    while attempts < MAX_ATTEMPTS:
        genomes = sane.ask(sane.init(np.random.default_rng([seed, g, 4])))
        w_in, w_out = decode_neurons(genomes.labels, genomes.weights, cp.N_INPUTS, cp.N_OUTPUTS)
        n = len(genomes)
        starts = (
            cp.random_starts(np.random.default_rng([seed, g, 2]), n)
            if start == "random"
            else np.zeros((n, 4))
        )
        steps = cp.balance(w_in, w_out, starts)
        won = np.flatnonzero(steps >= cp.SUCCESS_STEPS)
        g += 1
        if won.size:
            i = int(won[0])
            score = cp.generalization(w_in[i], w_out[i])
            return Run(seed, True, attempts + i + 1, g, score)
        attempts += n
    return Run(seed, False, attempts, g, None)


def sane_run(start: str, formation: str, **overrides: object) -> Callable[[int], Run]:
    params = cp.paper_params(**overrides)

    def run(seed: int) -> Run:
        r = cp.evolve_balancer(
            seed, max_attempts=MAX_ATTEMPTS, start=start, formation=formation, params=params
        )
        score = cp.generalization(r.w_in, r.w_out) if r.success else None
        return Run(seed, r.success, r.attempts, r.generations, score)

    return run


VARIANTS: dict[str, tuple[str, Callable[[int], Run]]] = {
    "hierarchical": ("our HierarchicalSANE, random starts", sane_run("random", "hierarchical")),
    "hierarchical-center": (
        "our HierarchicalSANE, centred starts",
        sane_run("center", "hierarchical"),
    ),
    "random-formation": (
        "1996 formation (random neurons per network), random starts",
        sane_run("random", "random"),
    ),
    "ml96-settings": (
        "1996 formation + top 25% breed, worst 50% replaced, neuron fitness = mean of all "
        "its networks, random starts",
        sane_run(
            "random",
            "random",
            top_fraction=0.25,
            replace_fraction=0.5,
            neuron_fitness_top_k=cp.NETWORKS_PER_GENERATION,
        ),
    ),
    "random-search": (
        "random search (no learning), random starts",
        lambda seed: random_search(seed, "random"),
    ),
    "random-search-center": (
        "random search (no learning), centred starts",
        lambda seed: random_search(seed, "center"),
    ),
}


def summary(runs: list[Run], wall_s: float) -> dict[str, object]:
    ok = [r for r in runs if r.success]
    att = [r.attempts for r in ok]
    gen = [r.generalization for r in ok if r.generalization is not None]
    return {
        "seeds": len(runs),
        "success_rate": len(ok) / len(runs),
        "attempts_mean": statistics.fmean(att) if att else None,
        "attempts_median": statistics.median(att) if att else None,
        "attempts_sd": statistics.stdev(att) if len(att) > 1 else None,
        "attempts_best": min(att) if att else None,
        "attempts_worst": max(att) if att else None,
        "generations_mean": statistics.fmean(r.generations for r in ok) if ok else None,
        "generalization_mean": statistics.fmean(gen) if gen else None,
        "generalization_median": statistics.median(gen) if gen else None,
        "generalization_min": min(gen) if gen else None,
        "wall_time_s": round(wall_s, 1),
        "runs": [r.__dict__ for r in runs],
    }


def fmt(v: object) -> str:
    return "-" if v is None else f"{v:.0f}" if isinstance(v, float) else str(v)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0..N-1 (default 20)")
    parser.add_argument("--out", type=Path, help="write the results as JSON to FILE")
    parser.add_argument("--compare", action="store_true", help="also run the explanatory variants")
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    names = list(VARIANTS) if args.compare else ["hierarchical"]
    results: dict[str, dict[str, object]] = {}
    overall = tqdm(total=len(names) * args.seeds, desc="runs", unit="run")
    for name in names:
        label, run = VARIANTS[name]
        t0 = time.perf_counter()
        runs = []
        for seed in range(args.seeds):
            overall.set_postfix_str(f"{name} seed {seed}")
            runs.append(run(seed))
            overall.update()
        results[name] = {"label": label, **summary(runs, time.perf_counter() - t0)}
    overall.close()
    print(
        "\n| variant | seeds | success | mean | median | sd | best | worst | generalization "
        "(of 625, mean / min) | wall [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for s in results.values():
        print(
            f"| {s['label']} | {s['seeds']} | {s['success_rate']:.0%} | "
            f"{fmt(s['attempts_mean'])} | {fmt(s['attempts_median'])} | "
            f"{fmt(s['attempts_sd'])} | {fmt(s['attempts_best'])} | "
            f"{fmt(s['attempts_worst'])} | {fmt(s['generalization_mean'])} / "
            f"{fmt(s['generalization_min'])} | {s['wall_time_s']} |"
        )
    if args.out:
        meta = {
            "command": "python docs/experiments/sane_cartpole.py --seeds "
            f"{args.seeds}{' --compare' if args.compare else ''}",
            "max_attempts": MAX_ATTEMPTS,
            "success_steps": cp.SUCCESS_STEPS,
        }
        args.out.write_text(json.dumps({"meta": meta, "results": results}, indent=1) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
