"""Runs are never lost or mixed, workers never orphaned, bad input is one clear line.

Each test covers one failure found by trying the toolkit as a careful user would (see
``docs/hardening.md`` for the table of failures, before and after).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import oscar_kit as ok
from oscar_kit.cli import main
from oscar_kit.errors import FolderLocked, InvalidArgument, RunExists, URDFError
from oscar_kit.evolution import CHECKPOINT, EvolutionConfig, EvolutionRun
from oscar_kit.files import FolderLock, read_npz, temporary_path
from oscar_kit.sane import SANEParams

TINY = SANEParams(n_neurons=40, n_blueprints=10)
TINY_ARGS = ["--recipe", "paper", "--set", "params.n_neurons=40,params.n_blueprints=10"]


def _config(**kw) -> EvolutionConfig:
    base = dict(generations=2, seed=3, params=TINY, checkpoint_every=1, final_protocol=False)
    base.update(kw)
    return EvolutionConfig(**base)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.name != ".lock"}


def _tiny_grid_env(tmp_path: Path) -> dict[str, str]:
    """Environment for CLI subprocesses: this checkout first on the path."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(Path(__file__).resolve().parent.parent), env.get("PYTHONPATH", "")]
    )
    return env


def _one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr and "allow_pickle" not in stderr
    return lines[0]


# ---------------------------------------------------------------- 1-3: one run per folder
def test_a_second_run_into_a_locked_folder_is_refused(robot, tmp_path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    with FolderLock(out, "evolution run"):
        with pytest.raises(FolderLocked, match="in use by another evolution run"):
            EvolutionRun(_config(), out, robot=robot, progress=False).run()
        assert _snapshot(out) == {}
    # Released: the folder can be used; temporary names are unique per writer.
    EvolutionRun(_config(), out, robot=robot, progress=False).run()
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
    assert temporary_path(out / "x") != temporary_path(out / "x")


def test_concurrent_cli_runs_into_one_folder(tmp_path) -> None:
    """Two ``evolve`` processes started together into one --out: one runs, the other is
    refused with one line, and the folder holds one consistent run."""
    env = _tiny_grid_env(tmp_path)
    out = tmp_path / "shared"
    cmd = [sys.executable, "-m", "oscar_kit.cli", "evolve", *TINY_ARGS, "--generations", "30"]
    procs = [
        subprocess.Popen(
            [*cmd, "--seed", str(seed), "--out", str(out), "--json"],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for seed in (3, 4)
    ]
    results = [p.communicate(timeout=600) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 2], results
    loser = results[[p.returncode for p in procs].index(2)][1]
    assert re.search(r"in use by another evolution run|already holds a run", _one_error_line(loser))
    winner_seed = (3, 4)[[p.returncode for p in procs].index(0)]
    config = json.loads((out / "config.json").read_text())
    meta = read_npz(out / CHECKPOINT, "checkpoint")
    saved = json.loads(str(meta["meta"]))["config"]
    assert config["seed"] == saved["seed"] == winner_seed


def test_a_refused_resume_changes_nothing(robot, tmp_path) -> None:
    out = tmp_path / "run"
    EvolutionRun(_config(), out, robot=robot, progress=False).run()
    before = _snapshot(out)
    with pytest.raises(InvalidArgument, match="belongs to another run"):
        EvolutionRun(_config(seed=4), out, robot=robot, progress=False).run(resume=True)
    assert _snapshot(out) == before


def test_a_finished_run_is_not_replaced_without_overwrite(robot, tmp_path) -> None:
    out = tmp_path / "run"
    EvolutionRun(_config(), out, robot=robot, progress=False).run()
    before = _snapshot(out)
    with pytest.raises(RunExists, match="--resume.*--overwrite"):
        EvolutionRun(_config(seed=4), out, robot=robot, progress=False).run()
    assert _snapshot(out) == before
    EvolutionRun(_config(seed=4), out, robot=robot, progress=False).run(overwrite=True)
    assert json.loads((out / "config.json").read_text())["seed"] == 4
    with pytest.raises(InvalidArgument, match="exclude each other"):
        EvolutionRun(_config(seed=4), out, robot=robot, progress=False).run(
            resume=True, overwrite=True
        )


# ---------------------------------------------------------------- 4-5: signals
def _children(pid: int) -> set[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return set()
    return {int(x) for x in text.split()}


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "State:\tZ" not in status


def _start_with_workers(tmp_path: Path, name: str) -> tuple[subprocess.Popen[str], set[int]]:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "oscar_kit.cli",
            "evolve",
            *TINY_ARGS,
            "--generations",
            "100000",
            "--workers",
            "2",
            "--checkpoint-every",
            "100000",
            "--out",
            str(tmp_path / name),
            "--json",
        ],
        env=_tiny_grid_env(tmp_path),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    kids: set[int] = set()
    while time.monotonic() < deadline:
        # The pool's workers (and multiprocessing's resource tracker) are children.
        kids = _children(proc.pid)
        if len(kids) >= 2 and (tmp_path / name / "config.json").exists():
            break
        time.sleep(0.2)
    assert len(kids) >= 2, "the worker pool did not start"
    # A worker starts in about 2-3 s here (it imports the toolkit, Pinocchio and numba and
    # loads the compiled move); then a few generations of this tiny run follow.
    time.sleep(6.0)
    return proc, kids


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_workers_die_with_their_parent(tmp_path, sig) -> None:
    proc, kids = _start_with_workers(tmp_path, f"run_{sig.name}")
    os.kill(proc.pid, sig)
    _, stderr = proc.communicate(timeout=120)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.2)
    assert not [k for k in kids if _alive(k)], "worker processes outlived their parent"
    if sig == signal.SIGTERM:
        assert proc.returncode == 143
        assert "terminated" in _one_error_line(stderr)
        # The generations done were checkpointed although --checkpoint-every was never reached.
        meta = json.loads(str(read_npz(tmp_path / "run_SIGTERM" / CHECKPOINT, "c")["meta"]))
        assert len(meta["history"]) >= 1
    else:
        assert proc.returncode == -signal.SIGKILL


def test_a_terminated_sweep_stops_its_runs_with_checkpoints(tmp_path) -> None:
    # SIGTERM reaches the sweep's own process only. Its two runs under way (of 100,000
    # generations) must stop with their checkpoints instead of the sweep waiting for them to
    # end, and the two queued behind them must not start on the freed workers.
    out = tmp_path / "sweep"
    settings = (
        "params.n_neurons=40,params.n_blueprints=10,generations=100000,checkpoint_every=100000"
    )
    grid = ["--set", settings, "--variant", "a", "--seeds", "0-3", "--workers", "2"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "oscar_kit.cli", "sweep", *grid, "--json", "--out", str(out)],
        env=_tiny_grid_env(tmp_path),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        runs = [out / "a" / f"seed{s}" for s in (0, 1)]
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not all((r / "config.json").exists() for r in runs):
            time.sleep(0.2)
        kids = _children(proc.pid)
        assert all((r / "config.json").exists() for r in runs), "the runs did not start"
        time.sleep(3.0)  # a few generations of each
        os.kill(proc.pid, signal.SIGTERM)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 143, stderr
    assert "terminated" in _one_error_line(stderr)
    deadline = time.monotonic() + 30  # the resource tracker ends a moment after the sweep
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.2)
    assert not [k for k in kids if _alive(k)], "worker processes outlived the sweep"
    for run in runs:
        meta = json.loads(str(read_npz(run / CHECKPOINT, "c")["meta"]))
        assert 1 <= len(meta["history"]) < 100000
    queued = [out / "a" / f"seed{s}" for s in (2, 3)]
    assert not [q for q in queued if (q / "config.json").exists()], "a queued run started"


def _interrupt_after(cmd: list, out: Path, env: dict, wait_s: float) -> int:
    """Start ``cmd`` for an endless run into ``out``, send Ctrl-C ``wait_s`` after it wrote its
    settings, check the one-line message, and return the generations its checkpoint kept."""
    shutil.rmtree(out, ignore_errors=True)
    proc = subprocess.Popen(
        [*cmd, "--generations", "100000", "--checkpoint-every", "100000", "--json", "--out", out],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A shell runs background jobs with SIGINT ignored, and Python keeps an ignored SIGINT;
        # give the child the default so that it sees Ctrl-C however the tests were started.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out / "config.json").exists():
        time.sleep(0.1)
    time.sleep(wait_s)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    line = _one_error_line(stderr)
    assert "interrupted" in line and "--resume" in line
    meta = json.loads(str(read_npz(out / CHECKPOINT, "checkpoint")["meta"]))
    return len(meta["history"])


def test_ctrl_c_checkpoints_and_resume_repeats_the_uninterrupted_run(tmp_path) -> None:
    env = _tiny_grid_env(tmp_path)
    cmd = [sys.executable, "-m", "oscar_kit.cli", "evolve", *TINY_ARGS, "--seed", "5"]
    out = tmp_path / "run"
    # Interrupted mid-run: later if the machine is so loaded that no generation was done yet
    # (an interrupt before the first keeps an empty checkpoint, which is checked too).
    for wait_s in (1.5, 5.0, 15.0):
        done = _interrupt_after(cmd, out, env, wait_s)
        if done >= 1:
            break
    assert 1 <= done < 100000
    # Resuming to `done + 3` generations gives the history of an uninterrupted run.
    n = str(done + 3)
    flags = ["--generations", n, "--checkpoint-every", "100000", "--json"]
    subprocess.run([*cmd, *flags, "--out", str(out), "--resume"], env=env, check=True)
    subprocess.run([*cmd, *flags, "--out", str(tmp_path / "straight")], env=env, check=True)

    def strip(path: Path) -> list[dict[str, float]]:
        rows = json.loads((path / "history.json").read_text())
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]

    assert strip(out) == strip(tmp_path / "straight")


# ---------------------------------------------------------------- 6-7: one clear line
def _flip(data: bytes, i: int) -> bytes:
    return data[:i] + bytes([data[i] ^ 0x55]) + data[i + 1 :]


def test_a_flipped_byte_anywhere_loads_or_is_refused_cleanly(tmp_path) -> None:
    good = ok.load_pretrained("primary", "hand").save(tmp_path / "good.npz").read_bytes()
    path = tmp_path / "flipped.npz"
    refused = 0
    for i in range(0, len(good), 7):
        path.write_bytes(_flip(good, i))
        try:
            ok.ControllerNetwork.load(path)
        except ok.OscarError:
            refused += 1
    assert refused > len(good) // 14  # most flips are caught (CRC, headers, fields)


def _damaged_files(tmp_path: Path) -> dict[str, Path]:
    good = ok.load_pretrained("primary", "hand").save(tmp_path / "good.npz").read_bytes()
    variants = {
        "empty": b"",
        "truncated": good[: len(good) // 2],
        "flipped byte": _flip(good, len(good) // 2),
        "text": b"not a network\n",
    }
    paths = {}
    for name, data in variants.items():
        path = tmp_path / f"{name.replace(' ', '_')}.npz"
        path.write_bytes(data)
        paths[name] = path
    return paths


def test_damaged_network_files_are_one_line(tmp_path, capsys) -> None:
    for name, path in _damaged_files(tmp_path).items():
        for argv in (
            ["evaluate", "--controller", str(path), "--json"],
            ["view", "--controller", str(path), "--html", str(tmp_path / "p.html")],
            [
                "evolve",
                "--stage",
                "secondary",
                "--primary",
                str(path),
                "--out",
                str(tmp_path / f"sec_{path.stem}"),
            ],
        ):
            assert main(argv) == 2, (name, argv)
            err = capsys.readouterr().err
            line = _one_error_line(err)
            assert str(path) in line, line
        assert not (tmp_path / "p.html").exists()


def test_damaged_checkpoint_on_resume_is_one_line(robot, tmp_path, capsys) -> None:
    out = tmp_path / "run"
    EvolutionRun(_config(), out, robot=robot, progress=False).run()
    data = (out / CHECKPOINT).read_bytes()
    for damaged in (data[: len(data) // 3], b"", data[:500] + b"\x00" * 64 + data[564:]):
        (out / CHECKPOINT).write_bytes(damaged)
        before = _snapshot(out)
        with pytest.raises(ok.OscarError, match="checkpoint"):
            EvolutionRun(_config(), out, robot=robot, progress=False).run(resume=True)
        assert _snapshot(out) == before


def test_paths_and_seeds_are_checked_before_any_work(tmp_path, capsys) -> None:
    existing = tmp_path / "a_file"
    existing.write_text("x")
    cases = [
        (["evolve", "--seed", "-1", "--out", str(tmp_path / "neg")], ">= 0"),
        (["evolve", "--out", str(existing)], "is an existing file"),
        (["evolve", "--out", "/proc/oscar_kit_test/run"], "cannot be written"),
        (["evaluate", "--baseline", "dls", "--seed", "-1"], ">= 0"),
        (["view", "--baseline", "dls", "--html", str(tmp_path)], "is a folder"),
        (["view", "--baseline", "dls", "--html", str(tmp_path / "no" / "p.html")], "not exist"),
        (["sweep", "--variant", "a", "--seeds", "0", "--out", str(existing)], "existing file"),
        (["reproduce", "--quick", "--out", str(existing)], "existing file"),
        (["demo", "--out", str(existing)], "existing file"),
    ]
    for argv, message in cases:
        started = time.perf_counter()
        assert main(argv) == 2, argv
        assert message in _one_error_line(capsys.readouterr().err), argv
        assert time.perf_counter() - started < 20, f"{argv} ran work before failing"
    assert not (tmp_path / "neg").exists()


def test_messages_say_what_is_wrong(tmp_path) -> None:
    # A non-.npz file: no suggestion to allow pickles (it holds none).
    text = tmp_path / "notes.npz"
    text.write_text("hello")
    with pytest.raises(ok.OscarError) as err:
        ok.ControllerNetwork.load(text)
    assert "allow_pickle" not in str(err.value) and "not an .npz archive" in str(err.value)
    # A pickled payload is refused and named as such.
    np.savez(tmp_path / "pickle.npz", x=np.array([object()], dtype=object))
    with pytest.raises(ok.OscarError, match="pickle"):
        ok.ControllerNetwork.load(tmp_path / "pickle.npz")
    with pytest.raises(InvalidArgument, match=r"finite.*row 0"):
        ok.evaluate(lambda obs: ok.Action.halt(), targets=[[np.nan, 0.0, 0.0]])
    with pytest.raises(InvalidArgument, match=r"shape \(n, 3\)"):
        ok.evaluate(lambda obs: ok.Action.halt(), targets=[1.0, 2.0])
    urdf = (Path(ok.Oscar6().urdf_path)).read_text()
    missing = re.sub(r'<joint name="joint2".*?</joint>', "", urdf, flags=re.S)
    (tmp_path / "missing.urdf").write_text(missing)
    with pytest.raises(URDFError, match="no parent joint.*is a joint missing"):
        ok.Oscar6(tmp_path / "missing.urdf")
    (tmp_path / "child.urdf").write_text(urdf.replace('link="link3"', 'link="nowhere"', 1))
    with pytest.raises(URDFError, match="names .* link 'nowhere', which is not defined"):
        ok.Oscar6(tmp_path / "child.urdf")
