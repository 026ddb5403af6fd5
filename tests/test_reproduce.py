"""``oscar-kit reproduce --quick``: every artefact is written and consistent."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import oscar_kit as ok
from oscar_kit.errors import InvalidArgument
from oscar_kit.evaluation import validation_targets
from oscar_kit.reproduce import select_run


def test_quick_reproduction(tmp_path) -> None:
    out = tmp_path / "rep"
    subprocess.run(
        [sys.executable, "-m", "oscar_kit.cli", "reproduce", "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        check=True,
        timeout=900,
    )
    results = json.loads((out / "results.json").read_text())
    assert set(results["modes"]) == {"hand", "full_arm"}
    hand = results["modes"]["hand"]
    assert hand["dls"]["n_trials"] == 587
    assert abs(hand["dls"]["pct_collision"] - 10.562) < 1e-3
    assert len(hand["primary"]["runs"]) == 2 and len(hand["secondary"]["runs"]) == 2
    assert len(hand["primary"]["fig5"]["mean"]) == results["plan"]["primary_generations"]
    for name in (
        "fig5_primary.png",
        "fig6_secondary.png",
        "fig7_within_10cm.png",
        "collisions.png",
    ):
        assert (out / name).stat().st_size > 10_000
    report = (out / "report.md").read_text()
    assert "| DLS baseline: % collisions | 11% |" in report and "Where we miss the paper" in report
    # The run to ship is chosen on the validation protocol (training targets), not the test set.
    validation = hand["primary"]["validation"]
    assert len(validation) == 2 and validation[0]["n_trials"] > 1000
    assert hand["primary"]["selected_seed"] == select_run(validation)
    assert "## Networks to ship" in report and "chosen without the test set" in report


def test_select_run_prefers_within_10cm_then_distance() -> None:
    runs = [
        {"pct_within_10cm": 20.0, "mean_final_distance_cm": 30.0},
        {"pct_within_10cm": 25.0, "mean_final_distance_cm": 50.0},
        {"pct_within_10cm": 25.0, "mean_final_distance_cm": 40.0},
    ]
    assert select_run(runs) == 2
    with pytest.raises(InvalidArgument, match="at least one run"):
        select_run([])


def test_validation_targets_are_training_targets() -> None:
    targets = validation_targets()
    np.testing.assert_array_equal(targets, ok.paper_targets().train[:100])
    test = ok.paper_targets().test
    assert not np.any(np.all(np.isclose(targets[:, None, :], test[None, :, :]), axis=2))
