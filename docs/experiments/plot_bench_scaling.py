"""Plot hand-mode arm-moves per second against batch size from an ``oscar-kit bench --json``
report with the ``scaling`` section (``oscar-kit bench --scaling --json > bench.json``).

Run: ``python docs/experiments/plot_bench_scaling.py docs/performance/bench.json
docs/images/bench_scaling.png``.
"""

from __future__ import annotations

import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def main(source: str, out: str) -> None:
    with open(source) as f:
        report = json.load(f)
    rows = report["scaling"]["moves_per_s"]
    sizes = [int(b) for b in rows]
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for name, label in (("batched", "numpy lock-step"), ("compiled", "compiled move")):
        if all(name in rows[str(b)] for b in sizes):
            ax.plot(sizes, [rows[str(b)][name] for b in sizes], marker="o", label=label)
    mujoco = report["modes"]["hand"]["moves_per_s"].get("mujoco")
    if mujoco:
        ax.axhline(mujoco, color="grey", linestyle="--", label="MuJoCo loop (B = 200)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("batch size B (trials in lock-step)")
    ax.set_ylabel("arm moves per CPU-second (one core)")
    ax.set_title("Hand mode: cost per move against batch size")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
