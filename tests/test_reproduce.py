"""``oscar-kit reproduce --quick``: every artefact is written and consistent."""

from __future__ import annotations

import json
import subprocess
import sys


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
