"""Shipped controllers: provenance, and their measured numbers on the full protocol.

These are the best networks evolved so far; they do **not** reach SPEC §8 (see
docs/evolution_findings.md). The assertions pin what they measure so a change that alters
them is noticed.
"""

from __future__ import annotations

import pytest

import oscar_kit as ok
from oscar_kit.errors import FileFormatError, UnknownName
from oscar_kit.pretrained import pretrained_two_stage


def test_shipped_controllers_and_provenance() -> None:
    assert {"primary_hand", "secondary_hand"} <= set(ok.pretrained_names())
    for stage in ("primary", "secondary"):
        net = ok.load_pretrained(stage, mode="hand")
        assert net.stage == stage
        meta = net.metadata
        assert meta["mode"] == "hand" and meta["seed"] == 2
        assert meta["provenance"]["command"].startswith(".venv/bin/oscar-kit evolve")
        assert len(meta["provenance"]["git"]) == 40 and meta["provenance"]["oscar_kit_version"]


def test_missing_and_bad_names() -> None:
    with pytest.raises(UnknownName, match="valid stages are"):
        ok.load_pretrained("tertiary")
    if "primary_full_arm" not in ok.pretrained_names():
        with pytest.raises(FileFormatError, match="shipped: primary_hand"):
            ok.load_pretrained("primary", mode="full_arm")


def test_primary_hand_on_the_full_protocol(robot) -> None:
    report = ok.evaluate(ok.load_pretrained("primary", "hand"), mode="hand", seed=0, robot=robot)
    assert report.n_trials == 587
    assert report.pct_within_10cm == pytest.approx(45.656, abs=1e-3)
    assert report.pct_collision == pytest.approx(7.666, abs=1e-3)
    assert report.mean_final_distance_cm == pytest.approx(38.464, abs=1e-3)


def test_two_stage_hand_on_the_full_protocol(robot) -> None:
    report = ok.evaluate(
        pretrained_two_stage("hand"), mode="hand", seed=0, robot=robot, max_moves=80
    )
    assert report.pct_within_10cm == pytest.approx(51.278, abs=1e-3)
    assert report.mean_final_distance_cm == pytest.approx(37.724, abs=1e-3)
