"""A regular (non-editable) install ships the URDF as package data and finds it."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(out),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
    )
    (path,) = out.glob("oscar_kit-*.whl")
    return path


def test_wheel_contains_urdf_and_packages(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    assert "oscar_kit/_urdf/oscar6.urdf" in names
    assert "oscar_kit/_urdf/README.md" in names
    assert "baselines/__init__.py" in names
    assert not any(n.startswith("tests/") for n in names)


def test_installed_wheel_finds_its_urdf(wheel: Path, tmp_path: Path) -> None:
    target = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "-q",
            "--target",
            str(target),
            str(wheel),
        ],
        check=True,
        capture_output=True,
    )
    code = (
        "import oscar_kit as ok; r = ok.Oscar6(); "
        "print(ok.__file__); print(r.urdf_path); print(r.hand_position(r.neutral())[2])"
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    assert out[0].startswith(str(target))
    assert out[1] == str(target / "oscar_kit" / "_urdf" / "oscar6.urdf")
    assert float(out[2]) == pytest.approx(1.84)
