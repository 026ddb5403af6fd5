"""Shipped controllers: provenance, and their measured numbers on the full protocol.

These are the networks of the reproduction run chosen on the validation protocol (training
targets; ``oscar_kit.reproduce.select_run``), evolved with the ``default`` recipe. They do **not**
reach the paper's numbers (docs/recipes.md). The assertions pin what they measure so a change
that alters them is noticed.

The hand primary is run 3 of the sweep that measured ``full_step_at=0.8`` with the recipe's
other settings (``reproduce`` read it back as its run 3); so its command names the sweep, and
the test checks its recorded settings against the recipe instead. The full-arm primary is, in
the same way, run 9 of the sweep that measured the arm layout's reflex at 20 cm
(``docs/sensor_layouts.md``), read back by ``reproduce`` as its run 9; its secondary was
evolved with the recipe's secondary stage behind it and read back too.
"""

from __future__ import annotations

import pytest

import oscar_kit as ok
from oscar_kit.errors import FileFormatError, UnknownName
from oscar_kit.network import network_digest
from oscar_kit.pretrained import pretrained_two_stage
from oscar_kit.recipes import get_recipe

SHIPPED_SEED = {"hand": 3, "full_arm": 9}


def test_shipped_controllers_and_provenance() -> None:
    assert set(ok.pretrained_names()) == {
        "primary_hand",
        "secondary_hand",
        "primary_full_arm",
        "secondary_full_arm",
    }
    for stage in ("primary", "secondary"):
        for mode in ("hand", "full_arm"):
            net = ok.load_pretrained(stage, mode=mode)
            assert net.stage == stage
            meta = net.metadata
            assert meta["mode"] == mode and meta["seed"] == SHIPPED_SEED[mode]
            command = meta["provenance"]["command"]
            # The console script, or the same CLI as a module (python -m oscar_kit.cli).
            program = command.split(" ", 1)[0]
            assert program.endswith(("oscar-kit", "oscar_kit/cli.py")), command
            assert net.joint_limits == "saturate"
            if stage == "primary":
                _assert_default_recipe_primary(meta, mode)
            if (stage, mode) == ("primary", "hand"):
                assert command == f"oscar-kit sweep (variant fs08, seed {meta['seed']})"
            elif (stage, mode) == ("primary", "full_arm"):
                assert command == f"oscar-kit sweep (variant fa_arm20sc_last, seed {meta['seed']})"
            else:
                # Evolved with the default recipe, under saturating limits.
                assert "recipe default" in command
                assert f"--seed {meta['seed']}" in command or "reproduce --full" in command
            assert len(meta["provenance"]["git"]) == 40 and meta["provenance"]["oscar_kit_version"]


def _assert_default_recipe_primary(meta: dict, mode: str) -> None:
    """The settings a shipped primary records are those of the ``default`` recipe."""
    want = get_recipe("default").settings("primary", mode)
    for key in ("joint_limits", "input_scale", "output_scale", "full_step_at"):
        assert meta[key] == want[key], key
    assert meta["polish"]["polish_generations"] == want["polish_generations"]
    for key in ("reflex_generations", "reflex_sensors", "reflex_blocked", "reflex_penalty"):
        assert meta["reflex"][key] == want[key], key
    assert meta["reflex"].get("reflex_keep", "best") == want["reflex_keep"]
    assert meta["reflex"]["reflex_blocked_rule"] == want.get("reflex_blocked_rule", "hand_path")


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_secondary_ran_behind_the_shipped_primary(mode) -> None:
    primary = ok.load_pretrained("primary", mode)
    secondary = ok.load_pretrained("secondary", mode)
    assert secondary.metadata["primary_digest"] == network_digest(primary)
    assert secondary.metadata["seed"] == primary.metadata["seed"]


def test_missing_and_bad_names() -> None:
    with pytest.raises(UnknownName, match="valid stages are"):
        ok.load_pretrained("tertiary")
    with pytest.raises(UnknownName, match="valid modes are"):
        ok.load_pretrained("primary", mode="arm")  # type: ignore[arg-type]


def test_not_shipped_lists_what_is(monkeypatch) -> None:
    import oscar_kit.pretrained as pretrained

    monkeypatch.setattr(pretrained, "pretrained_names", lambda: ("primary_hand",))
    with pytest.raises(
        FileFormatError, match="no shipped secondary controller.*shipped: primary_hand"
    ):
        pretrained.load_pretrained("secondary", mode="hand")


def test_primary_hand_on_the_full_protocol(robot) -> None:
    report = ok.evaluate(ok.load_pretrained("primary", "hand"), mode="hand", seed=0, robot=robot)
    assert report.n_trials == 587
    assert report.joint_limits == "saturate"  # replayed under the rule it was evolved under
    # ... and under the sensors its reflex turned to the hand frame.
    assert ok.load_pretrained("primary", "hand").layout.name == "paper_camera"
    assert report.pct_within_10cm == pytest.approx(86.712, abs=1e-3)
    assert report.pct_collision == pytest.approx(4.429, abs=1e-3)
    assert report.mean_final_distance_cm == pytest.approx(9.087, abs=1e-3)


def test_two_stage_hand_on_the_full_protocol(robot) -> None:
    report = ok.evaluate(
        pretrained_two_stage("hand"), mode="hand", seed=0, robot=robot, max_moves=80
    )
    assert report.pct_within_10cm == pytest.approx(91.141, abs=1e-3)
    assert report.pct_within_1cm == pytest.approx(84.157, abs=1e-3)
    assert report.mean_final_distance_cm == pytest.approx(5.787, abs=1e-3)


def test_full_arm_controllers_on_the_full_protocol(robot) -> None:
    # The primary's reflex grew the arm layout's forearm rings into it beside the hand-frame
    # sensors, all read at 20 cm (17 inputs); its secondary runs under the same layout read at
    # 10 cm and reads only the six.
    primary_net = ok.load_pretrained("primary", "full_arm")
    secondary = ok.load_pretrained("secondary", "full_arm")
    assert (primary_net.layout.name, primary_net.n_inputs) == ("arm_camera_20cm", 17)
    assert (secondary.layout.name, secondary.n_inputs) == ("arm_camera_20cm@10cm", 17)
    assert secondary.layout.shortens(primary_net.layout)
    assert secondary.metadata["evolved_sensors"]["name"] == "paper_camera"
    assert not secondary.w_in[:, 9:].any() and secondary.w_in[:, 3:9].any()
    primary = ok.evaluate(primary_net, mode="full_arm", robot=robot)
    assert primary.pct_within_10cm == pytest.approx(71.210, abs=1e-3)
    assert primary.pct_collision == pytest.approx(10.392, abs=1e-3)
    assert primary.mean_final_distance_cm == pytest.approx(18.637, abs=1e-3)
    both = ok.evaluate(pretrained_two_stage("full_arm"), mode="full_arm", robot=robot, max_moves=80)
    assert both.pct_within_10cm == pytest.approx(80.409, abs=1e-3)
    assert both.pct_within_1cm == pytest.approx(53.492, abs=1e-3)
    assert both.pct_collision == pytest.approx(14.651, abs=1e-3)
    assert both.mean_final_distance_cm == pytest.approx(14.957, abs=1e-3)
