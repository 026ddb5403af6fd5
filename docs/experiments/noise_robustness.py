"""Evolved networks with and without sensor noise, run by run, on the validation and test
protocols (hand or full-arm mode, as each network records).

Each group of networks is a folder of runs (``oscar-kit sweep ... --out DIR`` makes one per
variant: ``DIR/<variant>/seed<k>/best.npz``), or one ``.npz`` file. Every network runs under the
rules it records, noise-free and then with Gaussian noise of 1 cm and a 5% dropout on its
layout (seeded, so every network meets the same noise on the same trial), on:

* the validation protocol (the test protocol's rules on the first 100 training targets, 1,153
  trials), which variants are chosen on;
* the test protocol (the 50 test targets, 587 trials), which only reports.

Run: ``python docs/experiments/noise_robustness.py --networks "LABEL=FOLDER" [--networks ...]``
(batched; about 10 s a network on one core). ``--noise-cm X`` and ``--dropout P`` change the
noise (default 1 cm and 0.05, the whole-arm table's), e.g. to tell the Gaussian part from the
dropout; ``--clear-exact`` puts the noise on what is seen only (a clear sensor reads
exactly the range, the layout's ``noise_when_clear=False``). Prints one JSON object: per group, each
network's ``[% within 10 cm, % collisions, mean final distance cm]`` per protocol and noise,
and their mean and standard deviation.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np
from whole_arm_table import NOISE, network_groups  # the same noise and groups as that table

import oscar_kit as ok
from oscar_kit.evaluation import validation_targets
from oscar_kit.rollout.evaluate import evaluate_networks


def run(
    net: ok.ControllerNetwork, robot: ok.Oscar6, noise: dict[str, Any] = NOISE
) -> dict[str, list[float]]:
    """One network's numbers: ``{"validation"|"test" + ", noisy"?: [within, collisions,
    mean distance]}``, noisy under ``noise`` (``SensorLayout`` settings)."""
    out = {}
    for protocol, targets in (("validation", validation_targets()), ("test", None)):
        for noisy in (False, True):
            clean = net.rules.sensors.without_noise()
            layout = clean.replace(**noise) if noisy else clean
            rules = net.rules.replace(sensors=layout)
            report = evaluate_networks(net, robot=robot, targets=targets, rules=rules)
            out[protocol + (", noisy" if noisy else "")] = [
                report.pct_within_10cm,
                report.pct_collision,
                report.mean_final_distance_cm,
            ]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise-cm", type=float, default=NOISE["noise_cm"], metavar="CM")
    parser.add_argument("--dropout", type=float, default=NOISE["dropout"], metavar="P")
    parser.add_argument(
        "--clear-exact",
        action="store_true",
        help="noise on what is seen only: a clear sensor reads exactly the range",
    )
    groups = network_groups(parser)
    args = parser.parse_args()
    noise = {**NOISE, "noise_cm": args.noise_cm, "dropout": args.dropout}
    if args.clear_exact:
        noise["noise_when_clear"] = False
    robot = ok.Oscar6()
    table: dict[str, object] = {}
    for label, paths in groups.items():
        runs = [run(ok.ControllerNetwork.load(p), robot, noise) for p in paths]
        summary = {}
        for key in runs[0]:
            values = np.array([r[key] for r in runs])
            std = values.std(axis=0, ddof=1) if len(runs) > 1 else np.zeros(3)
            summary[key] = {"mean": values.mean(axis=0).tolist(), "std": std.tolist()}
        table[label] = {"networks": [str(p) for p in paths], "runs": runs, "summary": summary}
    print(json.dumps({"noise": noise, **table}, indent=1))


if __name__ == "__main__":
    main()
