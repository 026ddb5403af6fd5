"""The whole-arm table: DLS, the planner and evolved networks, in full-arm mode, on the paper
placements and on the held-out scenes of the generated benchmark, with and without sensor
noise.

Each group of networks is a folder of runs (``oscar-kit sweep ... --out DIR`` makes one per
variant: ``DIR/<variant>/seed<k>/best.npz``). Each network is evaluated under the rules and
layout it records, noise-free; "noisy" adds Gaussian noise of 1 cm and a 5% dropout to its
layout (seeded). DLS and the planner read no sensors, so noise does not change them; they are
evaluated once per scene set (``--no-baselines`` leaves them out).

Run: ``python docs/experiments/whole_arm_table.py --networks "LABEL=FOLDER" [--networks ...]
[--no-baselines] [--clear-exact]`` (``--clear-exact``: the noise falls on what is seen only,
a clear sensor reading exactly the range; about 10 minutes on one core for the baselines and
two groups of five).
Prints one JSON object: per controller and scene set, the mean and standard deviation over
the networks of % within 10 cm, % collisions and the mean final distance, and each network's
own numbers (``per_network``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import oscar_kit as ok
from baselines import DLSController
from baselines.planner import PlannerController
from oscar_kit.scene_gen import load_benchmark

NOISE = {"noise_cm": 1.0, "dropout": 0.05, "seed": 11}
KEYS = ("pct_within_10cm", "pct_collision", "mean_final_distance_cm")


def _summary(reports: list[dict[str, float]]) -> dict[str, object]:
    out: dict[str, object] = {"n": len(reports), "n_trials": reports[0]["n_trials"]}
    for key in KEYS:
        values = np.array([r[key] for r in reports])
        out[key] = [float(values.mean()), float(values.std(ddof=1)) if len(values) > 1 else 0.0]
    # Each network's own numbers, in the group's order, so that groups run apart can be
    # pooled afterwards.
    out["per_network"] = {key: [float(r[key]) for r in reports] for key in KEYS}
    return out


def network_groups(parser: argparse.ArgumentParser) -> dict[str, list[Path]]:
    """Adds ``--networks LABEL=FOLDER`` (repeatable) to ``parser``, parses the command line
    and returns each label's network files: every ``FOLDER/seed*/best.npz``, or ``FOLDER``
    itself if it is one ``.npz``. A label without files is a usage error."""
    parser.add_argument(
        "--networks",
        action="append",
        default=[],
        metavar="LABEL=FOLDER",
        help="a group: the best.npz of every FOLDER/seed*/, or one .npz (repeatable)",
    )
    args, _ = parser.parse_known_args()
    groups = {}
    for item in args.networks:
        label, sep, folder = item.partition("=")
        path = Path(folder)
        paths = [path] if path.suffix == ".npz" else sorted(path.glob("seed*/best.npz"))
        if not sep or not all(p.is_file() for p in paths) or not paths:
            parser.error(f"--networks {item!r}: want LABEL=FOLDER (seed*/best.npz) or LABEL=FILE")
        groups[label] = paths
    return groups


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-baselines", action="store_true", help="leave out DLS, planner")
    parser.add_argument(
        "--clear-exact",
        action="store_true",
        help="noise on what is seen only: a clear sensor reads exactly the range",
    )
    found = network_groups(parser)
    args = parser.parse_args()
    noise = {**NOISE, "noise_when_clear": False} if args.clear_exact else NOISE
    groups = {k: [ok.ControllerNetwork.load(p) for p in paths] for k, paths in found.items()}
    robot = ok.Oscar6()
    scene_sets = {"paper placements": None, "mixed-v1 test scenes": load_benchmark("mixed-v1").test}
    baselines: dict[str, ok.Controller] = {}
    if not args.no_baselines:
        baselines = {"DLS": DLSController(robot), "planner": PlannerController(robot, seed=0)}
    table: dict[str, dict[str, object]] = {}
    for where, scenes in scene_sets.items():
        row: dict[str, object] = {}
        for name, controller in baselines.items():
            report = ok.evaluate(controller, mode="full_arm", robot=robot, scenes=scenes)
            row[name] = _summary([report.to_dict()])
        for label, nets in groups.items():
            for noisy in (False, True):
                reports = []
                for net in nets:
                    clean = net.rules.sensors.without_noise()
                    layout = clean.replace(**noise) if noisy else clean
                    report = ok.evaluate(net, robot=robot, scenes=scenes, sensors=layout)
                    reports.append(report.to_dict())
                row[label + (", noisy" if noisy else "")] = _summary(reports)
        table[where] = row
    print(json.dumps({"noise": noise, **table}, indent=1))


if __name__ == "__main__":
    main()
