"""The ``oscar-kit`` command line."""

from __future__ import annotations

import subprocess
import sys

from oscar_kit.cli import main


def test_demo_prints_description_and_readout(capsys) -> None:
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "joint1" in out and "through the box" in out and "link2-box2" in out


def test_console_script_runs() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "oscar_kit.cli", "info"], capture_output=True, text=True, check=True
    )
    assert "oscar6: 6 joints" in result.stdout
