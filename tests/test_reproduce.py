"""``oscar-kit reproduce --quick``: every artefact is written and consistent."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import oscar_kit as ok
from oscar_kit.errors import InvalidArgument
from oscar_kit.evaluation import validation_targets
from oscar_kit.reproduce import _knobs, report_markdown, select_run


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
    assert set(results["recipes"]) == {"paper", "default"}
    assert set(results["dls"]) == {"hand", "full_arm"}
    assert results["packages"]["numpy"] == np.__version__
    assert results["dls"]["hand"]["n_trials"] == 587
    assert abs(results["dls"]["hand"]["pct_collision"] - 10.562) < 1e-3
    for recipe in ("paper", "default"):
        hand = results["recipes"][recipe]["modes"]["hand"]
        assert len(hand["primary"]["runs"]) == 2 and len(hand["secondary"]["runs"]) == 2
        assert len(hand["primary"]["fig5"]["mean"]) == 3  # the quick plan's generations
        runs = hand["primary"]["runs"]
        mean = np.mean([r["pct_within_10cm"] for r in runs])
        assert hand["primary"]["pct_within_10cm"]["mean"] == pytest.approx(mean)
        # The run to ship is chosen on the validation protocol (training targets).
        validation = hand["primary"]["validation"]
        assert len(validation) == 2 and validation[0]["n_trials"] > 1000
        assert hand["primary"]["selected_seed"] == select_run(validation)
        precision = hand["secondary"]["precision"]
        assert len(precision) == 2 and precision[0]["n_trials"] == 587
        for name in ("fig5_primary", "fig6_secondary", "fig7_within_10cm"):
            assert (out / f"{name}_{recipe}.png").stat().st_size > 10_000
    settings = results["recipes"]["default"]["settings"]
    assert settings["common_trials"] and settings["params"]["n_neurons"] == 160
    assert (out / "collisions.png").stat().st_size > 10_000
    report = (out / "report.md").read_text()
    assert "| DLS baseline: % collisions | 11% |" in report and "Where we miss the paper" in report
    assert "## Networks to ship" in report and "chosen without the test set" in report
    assert "### `default`" in report and "beyond the paper" in report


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


def test_reproduction_with_the_arm_layout(tmp_path) -> None:
    out = tmp_path / "arm"
    cmd = [sys.executable, "-m", "oscar_kit.cli", "reproduce", "--quick", "--out", str(out)]
    flags = ["--sensors", "arm", "--recipes", "paper", "--modes", "full_arm", "--runs", "1"]
    subprocess.run([*cmd, *flags], capture_output=True, text=True, check=True, timeout=900)
    for stage in ("primary", "secondary"):
        net = ok.ControllerNetwork.load(out / "paper" / "full_arm" / f"{stage}_seed0" / "best.npz")
        assert net.n_inputs == 17 and net.layout.name == "arm" and net.stage == stage
    assert '"sensors": "arm"' in (out / "report.md").read_text()
    bad = subprocess.run([*cmd, "--sensors", "everywhere"], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown sensor layout 'everywhere'" in bad.stderr


def test_reproduction_on_a_generated_benchmark(tmp_path) -> None:
    from oscar_kit.evaluation import protocol_trials
    from oscar_kit.scene_gen import load_benchmark

    out = tmp_path / "mixed"
    cmd = [sys.executable, "-m", "oscar_kit.cli", "reproduce", "--quick", "--out", str(out)]
    flags = ["--scenes", "mixed-v1", "--recipes", "paper", "--modes", "hand", "--runs", "1"]
    subprocess.run(
        [*cmd, *flags, "--json"], capture_output=True, text=True, check=True, timeout=900
    )
    results = json.loads((out / "results.json").read_text())
    assert results["plan"]["scenes"] == "mixed-v1"
    # DLS and the runs' final protocol are on the benchmark's held-out test scenes.
    trials, _ = protocol_trials(ok.Oscar6(), 0, scenes=list(load_benchmark("mixed-v1").test))
    assert results["dls"]["hand"]["n_trials"] == len(trials)
    run = out / "paper" / "hand" / "primary_seed0"
    assert json.loads((run / "config.json").read_text())["scenes"] == "mixed-v1"
    assert json.loads((run / "final_report.json").read_text())["n_trials"] == len(trials)
    assert "generated benchmark `mixed-v1`" in (out / "report.md").read_text()
    bad = subprocess.run([*cmd, "--scenes", "moon"], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown scene benchmark 'moon'" in bad.stderr


REPORTS = sorted((Path(__file__).parent.parent / "docs" / "reproduction").rglob("results.json"))


@pytest.mark.parametrize("results_path", REPORTS, ids=lambda p: p.parent.name)
def test_shipped_reports_describe_the_recipes_as_they_are(results_path: Path) -> None:
    """The shipped reproduction reports list every recipe's knobs as ``oscar_kit.recipes``
    has them now, and each ``report.md`` holds the report its ``results.json`` renders (a
    written note may precede it). A knob changed in the recipe without its report re-rendered
    fails here: put ``_knobs(recipe)`` into ``results.json`` and render it again, or run the
    reproduction again if the change alters what the report's runs measured."""
    results = json.loads(results_path.read_text())
    assert len(REPORTS) == 2
    for recipe, data in results["recipes"].items():
        assert data["knobs"] == _knobs(recipe), f"{results_path}: stale knobs of {recipe!r}"
    written = iter((results_path.parent / "report.md").read_text().splitlines())
    missing = [line for line in report_markdown(results).splitlines() if line not in written]
    assert not missing, f"report.md differs from its results.json from: {missing[0]!r}"
