"""The reflex's kept network against its search's last mean, on the validation protocol.

The reflex keeps the search mean with the most selection trials (500, training targets)
within 10 cm without a collision (``oscar_kit.evolution.polish.SelectionScore``). Where the
collisions keep falling after reaching has peaked, that rule keeps an early network. This
script rebuilds the last generation's CMA-ES mean from a finished run's
``reflex_checkpoint.pkl`` and scores it beside the kept ``best.npz`` on the validation
protocol (1,153 trials on the first 100 training targets; the test set is not used). It also
prints, from the run's ``reflex_history.csv``, the generation that a rule counting collisions
twice (within 10 cm without a collision, minus the collisions) would have kept.

Run: ``python docs/experiments/reflex_last.py RUN_DIR [RUN_DIR ...]`` (about a minute a run;
``docs/sensor_layouts.md``). Prints one JSON object per run.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import pickle
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

import oscar_kit as ok
from oscar_kit.evaluation import validation_targets
from oscar_kit.evolution.reflex import CHECKPOINT, Reflex
from oscar_kit.evolution.run import EvolutionRun
from oscar_kit.sweep import config_from_dict


def _scores(net: ok.ControllerNetwork) -> dict[str, float]:
    r = ok.evaluate(net, targets=validation_targets())
    return {
        "pct_within_10cm": r.pct_within_10cm,
        "pct_collision": r.pct_collision,
        "mean_final_distance_cm": r.mean_final_distance_cm,
    }


def compare(run_dir: Path) -> dict[str, object]:
    """The kept and the last reflex networks of one finished run (see the module docstring)."""
    config = config_from_dict(json.loads((run_dir / "config.json").read_text()))
    state = pickle.loads((run_dir / CHECKPOINT).read_bytes())
    polished = ok.ControllerNetwork.load(run_dir / "polished.npz")
    kept = ok.ControllerNetwork.load(run_dir / "best.npz")
    with tempfile.TemporaryDirectory() as tmp:
        # The run object only builds the trial runner and fitness here; it runs nothing.
        shutil.copy(run_dir / "config.json", Path(tmp) / "config.json")
        run = EvolutionRun(dataclasses.replace(config, workers=1), Path(tmp), progress=False)
        try:
            search = Reflex(run.config, run.runner, polished, run.fitness, Path(tmp))
            last = search.network(np.asarray(state["es"].mean), dict(kept.metadata))
        finally:
            run.close()
    with (run_dir / "reflex_history.csv").open() as fh:
        rows = list(csv.DictReader(fh))

    def twice(row: dict[str, str]) -> float:
        return float(row["select_pct_within"]) - float(row["select_pct_collision"])

    alt = max(rows, key=twice)
    return {
        "run": str(run_dir),
        "kept_generation": int(state["best_generation"]),
        "last_generation": int(state["generation"]),
        "kept": _scores(kept),
        "last": _scores(last),
        "collisions_twice_rule_generation": int(alt["polish_generation"]),
    }


def main(paths: list[str]) -> None:
    print(json.dumps([compare(Path(p)) for p in paths], indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
