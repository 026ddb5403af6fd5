"""Shared fixtures: one robot per session and seeded generators."""

from __future__ import annotations

import numpy as np
import pytest

import oscar_kit as ok


@pytest.fixture(scope="session")
def robot() -> ok.Oscar6:
    return ok.Oscar6()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


def random_configurations(
    robot: ok.Oscar6, rng: np.random.Generator, n: int, all_joints: bool = True
) -> np.ndarray:
    """``n`` configurations uniform within the joint limits (joints 4-6 zero unless all_joints)."""
    q = rng.uniform(robot.lower, robot.upper, size=(n, robot.nq))
    if not all_joints:
        q[:, 3:] = 0.0
    return q


def run_ray_script(script: str, tmp_path, *args: str, timeout: float = 400) -> dict:
    """Run ``script`` (Python source whose last stdout line is JSON) in a network namespace
    whose only interface is the loopback, so that the local Ray instance it starts binds to
    127.0.0.1 only (Ray binds to the node address, not to 127.0.0.1 on Linux); the process is
    stopped by its own id if it outlives ``timeout``. Ray's session files go to a temporary
    folder of their own (``RAY_TMPDIR``; short, as Ray's socket paths must be), removed after
    the run. Skips without Ray or ``unshare -n``."""
    import json
    import os
    import shutil
    import subprocess
    import sys
    import tempfile

    pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'oscar_kit[ray]'")
    if subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode != 0:
        pytest.skip("needs a network namespace (unshare -n, as root) to keep Ray on 127.0.0.1")
    path = tmp_path / "ray_script.py"
    path.write_text(script)
    ray_dir = tempfile.mkdtemp(prefix="oscar_ray_")
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_TMPDIR": ray_dir}
    command = " ".join([sys.executable, str(path), *args])
    proc = subprocess.Popen(
        ["unshare", "-n", "bash", "-c", f"ip link set lo up && exec {command}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        shutil.rmtree(ray_dir, ignore_errors=True)
    assert proc.returncode == 0, err[-2000:]
    return json.loads(out.strip().splitlines()[-1])
