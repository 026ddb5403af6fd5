"""The ``oscar-kit`` command line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from oscar_kit.cli import main


def test_info_prints_description_and_readout(capsys) -> None:
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "joint1" in out and "through the box" in out and "link2-box2" in out


def test_console_script_runs() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "oscar_kit.cli", "info"], capture_output=True, text=True, check=True
    )
    assert "oscar6: 6 joints" in result.stdout


def test_evaluate_json_is_one_object_on_stdout() -> None:
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "oscar_kit.cli",
            "evaluate",
            "--baseline",
            "dls",
            "--mode",
            "hand",
            "--json",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    report = json.loads(result.stdout)
    assert report["controller"] == "dls" and report["n_trials"] == 587
    assert report["pct_collision"] == pytest.approx(10.562, abs=1e-3)


def test_evaluate_table(capsys) -> None:
    assert main(["evaluate", "--baseline", "dls", "--mode", "hand"]) == 0
    out = capsys.readouterr().out
    assert "collisions" in out and "10.6 %" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["evaluate", "--baseline", "rrt"],
            "unknown baseline 'rrt'; valid baselines are: 'camera-linear', 'dls', 'joint-path'",
        ),
        (["evaluate", "--baseline", "dls", "--mode", "arm"], "valid modes are: 'hand', 'full_arm'"),
        (["evaluate", "--controller", "/no/such.npz"], "network file not found"),
        (
            ["evaluate", "--baseline", "dls", "--joint-limits", "clamp"],
            "unknown joint-limit rule 'clamp'; valid joint-limit rules are: 'end', 'saturate'",
        ),
        (
            ["evolve", "--out", "/tmp/never", "--joint-limits", "soft"],
            "valid joint-limit rules are: 'end', 'saturate'",
        ),
    ],
)
def test_cli_errors_are_one_line_exit_2(argv, message) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "oscar_kit.cli", *argv], capture_output=True, text=True
    )
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert result.stdout == ""


def test_demo_main_job(tmp_path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "oscar_kit.cli", "demo", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    assert "evolved primary" in result.stdout and "dls" in result.stdout
    assert (tmp_path / "demo_comparison.png").stat().st_size > 10_000
    page = tmp_path / "dls_vs_evolved.html"
    assert page.is_file() and page.stat().st_size > 500_000
    assert "meshcat page" in result.stdout
    rows = {
        (r["controller"], r["mode"]): r
        for r in json.loads((tmp_path / "demo_results.json").read_text())["table"]
    }
    assert rows[("joint-path (yardstick)", "hand")]["pct_within_10cm"] > 85.0
    assert rows[("camera-linear (yardstick)", "hand")]["pct_within_10cm"] > 60.0


def test_bench_json_is_one_object() -> None:
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "oscar_kit.cli",
            "bench",
            "--json",
            "--trials",
            "20",
            "--repeats",
            "1",
            "--no-mujoco",
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    report = json.loads(result.stdout)
    assert set(report["modes"]) == {"hand", "full_arm"}
    assert report["batch_size"] == 20
    for mode in ("hand", "full_arm"):
        data = report["modes"][mode]
        assert data["outcomes"]["serial"] == data["outcomes"]["batched"]  # same 20 trials
        assert data["moves_per_s"]["batched"] > 0 and data["moves_per_s"]["serial"] > 0


def test_sensor_layouts_and_scenes_on_the_command_line(tmp_path) -> None:
    """evolve --sensors arm records the layout; evaluate replays it, refuses another layout in
    one line, and runs on a generated benchmark's held-out scenes."""
    out = tmp_path / "arm"
    cli = [sys.executable, "-m", "oscar_kit.cli"]
    evolve = [
        *cli,
        "evolve",
        "--recipe",
        "paper",
        "--generations",
        "1",
        "--mode",
        "full_arm",
        "--sensors",
        "arm",
        "--sensor-noise",
        "0.5",
        "--set",
        "params.n_neurons=80,params.n_blueprints=20,final_protocol=false",
        "--out",
        str(out),
        "--json",
    ]
    subprocess.run(evolve, capture_output=True, text=True, check=True, timeout=600)
    net = out / "best.npz"
    from oscar_kit import ControllerNetwork

    saved = ControllerNetwork.load(net)
    assert saved.n_inputs == 17 and saved.layout.name == "arm" and saved.layout.noise_cm == 0.5
    report = subprocess.run(
        [*cli, "evaluate", "--controller", str(net), "--scenes", "mixed-v1", "--json"],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    data = json.loads(report.stdout)
    assert data["mode"] == "full_arm" and data["n_trials"] == 384
    bad = subprocess.run(
        [*cli, "evaluate", "--controller", str(net), "--sensors", "paper"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "reads sensor layout 'arm'" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
