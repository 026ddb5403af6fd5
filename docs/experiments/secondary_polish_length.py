"""A reproduction's secondary, polished longer: its finished SANE part is reused, the polish
runs again for N generations, and both protocols' two-stage precision are printed.

Usage: ``python docs/experiments/secondary_polish_length.py REPRO_DIR SEED N OUT_DIR [MODE]``,
where ``REPRO_DIR`` is an ``oscar-kit reproduce`` output folder (its
``default/MODE/secondary_seedSEED`` run is copied to ``OUT_DIR/seedSEED`` first) and ``MODE``
is ``hand`` (the default) or ``full_arm``. A run without a polish (the full-arm secondary
before the recipe polished it) goes on from its finished SANE stage into one, and a run
polished for fewer than N generations goes on from its polish checkpoint. About 6 min for
N = 1,200 on one core in hand mode (``docs/recipes.md``).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import oscar_kit as ok
from oscar_kit.collision import check_mode
from oscar_kit.evaluation import validation_targets
from oscar_kit.evolution import EvolutionRun
from oscar_kit.rollout.evaluate import two_stage_precision
from oscar_kit.sweep import config_from_dict


def main(repro: Path, seed: int, generations: int, out_dir: Path, mode: str = "hand") -> None:
    src = repro / "default" / check_mode(mode) / f"secondary_seed{seed}"
    dst = out_dir / f"seed{seed}"
    if not dst.exists():
        shutil.copytree(src, dst)
        done = json.loads((dst / "config.json").read_text()).get("polish_generations", 0)
        # A finished polish goes on into a longer one from its checkpoint (the same search as
        # the longer polish from the start, bit for bit); a shorter one starts again.
        stale = ["best.npz", "validation.json", "final_report.json"]
        if not 0 < done <= generations:
            stale += ["polish_checkpoint.pkl", "polish_history.csv"]
        for name in stale:
            (dst / name).unlink(missing_ok=True)
    settings = json.loads((dst / "config.json").read_text())
    settings.update(polish_generations=generations, final_protocol=False)
    EvolutionRun(config_from_dict(settings), dst, progress=False).run(resume=True)
    primary = ok.ControllerNetwork.load(settings["primary_path"])
    secondary = ok.ControllerNetwork.load(dst / "best.npz")
    report = {
        "seed": seed,
        "mode": mode,
        "polish_generations": generations,
        "validation": two_stage_precision(primary, secondary, targets=validation_targets()),
        "test": two_stage_precision(primary, secondary),
    }
    print(json.dumps(report))
    (dst / "precision.json").write_text(json.dumps(report))


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), Path(sys.argv[4]), *sys.argv[5:6])
