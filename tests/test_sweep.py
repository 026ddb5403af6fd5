"""The experiment runner on a tiny grid: tables, figure, resumption, determinism, errors."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from oscar_kit.errors import InvalidArgument, OscarError
from oscar_kit.evolution import EvolutionConfig, EvolutionRun
from oscar_kit.sweep import RUN_COLUMNS, Sweep, config_from_dict, parse_seeds

from .conftest import run_ray_script

TINY = {
    "generations": 2,
    "final_protocol": True,
    "params": {"n_neurons": 40, "n_blueprints": 10},
}


def _rows(path):
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_tiny_grid_writes_tables_and_figure(tmp_path) -> None:
    variants = {"raw": {}, "scaled": {"input_scale": 0.1, "trials_per_network": 2}}
    sweep = Sweep(variants, [0, 1], tmp_path / "sw", base=TINY)
    rows = sweep.run(progress=False)
    assert [(r["variant"], r["seed"]) for r in rows] == [
        ("raw", 0),
        ("raw", 1),
        ("scaled", 0),
        ("scaled", 1),
    ]
    runs = _rows(tmp_path / "sw" / "runs.csv")
    assert list(runs[0]) == list(RUN_COLUMNS) and len(runs) == 4
    history = _rows(tmp_path / "sw" / "history.csv")
    assert len(history) == 4 * 2 and history[0]["variant"] == "raw"
    summary = _rows(tmp_path / "sw" / "summary.csv")
    assert [s["variant"] for s in summary] == ["raw", "scaled"]
    within = [float(r["pct_within_10cm"]) for r in runs[:2]]
    assert float(summary[0]["pct_within_10cm_mean"]) == pytest.approx(sum(within) / 2)
    # A scaled variant's trials: 10 networks x 2 trials + 50 test trials per generation.
    assert int(runs[2]["trials_used"]) == 2 * (10 * 2 + 50)
    assert (tmp_path / "sw" / "comparison.png").stat().st_size > 10_000
    # Each run equals the same run made alone (where it runs changes nothing).
    alone = EvolutionRun(
        config_from_dict({**TINY, "input_scale": 0.1, "trials_per_network": 2, "seed": 1}),
        tmp_path / "alone",
        progress=False,
    ).run()
    assert alone.final_report is not None
    assert float(runs[3]["mean_final_distance_cm"]) == alone.final_report.mean_final_distance_cm
    saved = json.loads((tmp_path / "sw" / "scaled" / "seed1" / "config.json").read_text())
    assert saved["input_scale"] == 0.1 and saved["seed"] == 1


def test_resume_reads_finished_runs_and_refuses_another_grid(tmp_path, monkeypatch) -> None:
    out = tmp_path / "sw"
    first = Sweep({"a": {}}, [3], out, base=TINY).run(progress=False)
    # A finished run is read back, not run again.
    monkeypatch.setattr(EvolutionRun, "run", lambda *a, **k: pytest.fail("re-ran a run"))
    again = Sweep({"a": {}}, [3], out, base=TINY).run(progress=False)
    assert again == first
    with pytest.raises(InvalidArgument, match=r"holds another sweep.*\['a'\] have other"):
        Sweep({"a": {"input_scale": 0.5}}, [3], out, base=TINY).run(progress=False)
    with pytest.raises(InvalidArgument, match="base settings differ"):
        Sweep({"a": {}}, [3], out, base={**TINY, "generations": 3}).run(progress=False)


def test_a_grid_grows_by_seeds_and_variants_and_never_shrinks(tmp_path, monkeypatch) -> None:
    out = tmp_path / "sw"
    (first,) = Sweep({"a": {}}, [3], out, base=TINY).run(progress=False)
    ran: list[int] = []
    real_run = EvolutionRun.run

    def counting(self, *args, **kwargs):
        ran.append(self.config.seed)
        return real_run(self, *args, **kwargs)

    monkeypatch.setattr(EvolutionRun, "run", counting)
    # More seeds of the same variant: the finished run is read back, only the new one runs.
    rows = Sweep({"a": {}}, [3, 5], out, base=TINY).run(progress=False)
    assert ran == [5] and rows[0] == first and [r["seed"] for r in rows] == [3, 5]
    grid = json.loads((out / "sweep.json").read_text())
    assert grid["seeds"] == [3, 5]
    # A new variant beside it, then the grown grid again: nothing else runs.
    Sweep({"a": {}, "b": {"input_scale": 0.5}}, [3, 5], out, base=TINY).run(progress=False)
    assert ran == [5, 3, 5]
    again = Sweep({"a": {}, "b": {"input_scale": 0.5}}, [3, 5], out, base=TINY).run(progress=False)
    assert ran == [5, 3, 5] and len(_rows(out / "runs.csv")) == 4 and again[0] == first
    # A grid that leaves out seeds or variants of the folder's is refused: the record stays.
    with pytest.raises(InvalidArgument, match=r"leaves out its seeds \[5\]"):
        Sweep({"a": {}, "b": {"input_scale": 0.5}}, [3], out, base=TINY).run(progress=False)
    with pytest.raises(InvalidArgument, match=r"leaves out its variants \['b'\]"):
        Sweep({"a": {}}, [3, 5], out, base=TINY).run(progress=False)
    assert json.loads((out / "sweep.json").read_text())["variants"] == {
        "a": {},
        "b": {"input_scale": 0.5},
    }


def test_parallel_equals_serial(tmp_path) -> None:
    grid = {"a": {}, "b": {"common_trials": True, "trials_per_network": 2}}
    serial = Sweep(grid, [0], tmp_path / "s", base=TINY).run(progress=False)
    parallel = Sweep(grid, [0], tmp_path / "p", base=TINY, workers=2).run(progress=False)
    strip = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in serial]
    assert strip == [{k: v for k, v in r.items() if k != "wall_time_s"} for r in parallel]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"variants": {}}, "at least one variant"),
        ({"variants": {"a/b": {}}}, "names a folder"),
        ({"variants": {"a": {"seed": 3}}}, "set by the sweep"),
        ({"variants": {"a": {"input_scal": 0.1}}}, "unknown evolution setting"),
        ({"variants": {"a": {"params": {"n_neuron": 4}}}}, "unknown SANE parameter"),
        ({"variants": {"a": {"input_scale": -1}}}, "input_scale"),
        ({"variants": {"a": {"select_on": "testset"}}}, "select_on"),
        ({"variants": {"a": {}}, "seeds": []}, "at least one seed"),
        ({"variants": {"a": {}}, "seeds": [1, 1]}, "distinct"),
        ({"variants": {"a": {}}, "seeds": [-1]}, ">= 0"),
    ],
)
def test_bad_grids(tmp_path, kwargs, message) -> None:
    args = {"seeds": [0], **kwargs}
    with pytest.raises(OscarError, match=message):
        Sweep(args["variants"], args["seeds"], tmp_path / "x", base=TINY)


def test_parse_seeds() -> None:
    assert parse_seeds("0-2,9") == [0, 1, 2, 9]
    assert parse_seeds("4") == [4]
    with pytest.raises(InvalidArgument, match="seeds must look like"):
        parse_seeds("a-b")


def test_config_from_dict_round_trip() -> None:
    config = EvolutionConfig(generations=7, input_scale=0.1, common_trials=True)
    assert config_from_dict(config.to_dict()) == config


def test_cli_sweep_json_and_errors(tmp_path) -> None:
    grid = tmp_path / "grid.json"
    grid.write_text(json.dumps({"base": TINY, "variants": {"a": {}}, "seeds": [0]}))
    cmd = [sys.executable, "-m", "oscar_kit.cli", "sweep", "--grid", str(grid)]
    done = subprocess.run(
        [*cmd, "--out", str(tmp_path / "o"), "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["runs"][0]["variant"] == "a" and out["runs"][0]["n_trials"] == 587
    bad = subprocess.run(
        [*cmd, "--out", str(tmp_path / "o2"), "--variant", "b:nonsense=1"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert bad.returncode == 2 and "unknown evolution setting" in bad.stderr
    assert bad.stderr.count("\n") == 1


_RAY_SWEEP_CHILD = """
import json, sys
import ray
from oscar_kit.sweep import Sweep
tiny = {"generations": 2, "params": {"n_neurons": 40, "n_blueprints": 10}}
grid = {"a": {}, "b": {"output_scale": 0.1}}
out = sys.argv[1]
on_ray = Sweep(grid, [0], out + "/on_ray", base=tiny, workers=2, ray_address="local")
on_ray = on_ray.run(progress=False)
here = Sweep(grid, [0], out + "/here", base=tiny).run(progress=False)
strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]
print(json.dumps({"same": strip(on_ray) == strip(here), "down": not ray.is_initialized()}))
"""


def test_sweep_on_ray_equals_one_process(tmp_path) -> None:
    """A sweep whose runs are Ray tasks (a local instance on 127.0.0.1, stopped by the sweep)
    gives the rows of the same sweep run in one process."""
    result = run_ray_script(_RAY_SWEEP_CHILD, tmp_path, str(tmp_path))
    assert result["same"] and result["down"]


_RAY_INTERRUPT_CHILD = """
import json, sys, time
from pathlib import Path
import ray
from oscar_kit.sweep import RunSpec, _execute_ray, config_from_dict
# A cluster the sweep does not start (as with --ray-address HOST:PORT): one CPU, so the runs
# go one at a time and the sweep's end cannot shut them down with the cluster.
ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, configure_logging=False)
out = Path(sys.argv[1])
cfg = {"generations": 30, "final_protocol": True, "params": {"n_neurons": 40, "n_blueprints": 10}}
specs = [RunSpec("a", s, config_from_dict({**cfg, "seed": s}), out / f"seed{s}") for s in range(3)]
runs = _execute_ray(specs, 1, "auto")
started = time.perf_counter()
first, _ = next(runs)
one_run = time.perf_counter() - started  # an upper bound: it includes the worker's start
runs.close()  # what an interrupt does to the sweep at its yield
time.sleep(2.5 * one_run + 5.0)  # long enough for the other two runs to end, if they ran
ended = [(out / f"seed{s}" / "final_report.json").is_file() for s in range(3)]
print(json.dumps({"first": first, "ended": ended, "up": ray.is_initialized()}))
"""


def test_an_interrupted_sweep_leaves_no_run_on_a_ray_cluster(tmp_path) -> None:
    """Interrupted after its first run, a sweep on a Ray cluster it did not start cancels
    the rest: the queued run never starts and the running one stops (without the cancel,
    the cluster ran both to their end after the sweep had gone)."""
    result = run_ray_script(_RAY_INTERRUPT_CHILD, tmp_path, str(tmp_path))
    assert result["first"] == 0 and result["up"]
    assert result["ended"] == [True, False, False]
    assert not (tmp_path / "seed2").exists()


def test_a_polish_added_later_resumes_and_a_stale_secondary_is_rerun(tmp_path) -> None:
    from oscar_kit.network import ControllerNetwork, network_digest
    from oscar_kit.sweep import RunSpec, run_specs

    def primary(**extra: object) -> RunSpec:
        cfg = config_from_dict({**TINY, "seed": 1, **extra})
        return RunSpec("p", 1, cfg, tmp_path / "primary")

    def secondary() -> RunSpec:
        cfg = config_from_dict(
            {**TINY, "seed": 1, "stage": "secondary", "primary_path": str(primary_npz)}
        )
        return RunSpec("s", 1, cfg, tmp_path / "secondary")

    primary_npz = tmp_path / "primary" / "best.npz"
    first = run_specs([primary()], workers=1, progress=False)[0]
    before = ControllerNetwork.load(primary_npz)
    sec = run_specs([secondary()], workers=1, progress=False)[0]
    seen = ControllerNetwork.load(tmp_path / "secondary" / "best.npz")
    assert seen.metadata["primary_digest"] == network_digest(before)
    # The same settings: both read back, nothing re-run.
    assert run_specs([secondary()], workers=1, progress=False)[0]["row"] == sec["row"]
    polish = {
        "polish_generations": 3,
        "polish_trials": 4,
        "polish_popsize": 4,
        "polish_select_trials": 10,
        "polish_select_every": 1,
    }
    again = run_specs([primary(**polish)], workers=1, progress=False)[0]
    assert again["history"] == first["history"]  # the SANE generations were resumed, not re-run
    assert (tmp_path / "primary" / "polish_history.csv").is_file()
    after = ControllerNetwork.load(primary_npz)
    assert "polish" in after.metadata
    assert network_digest(after) != network_digest(before)
    assert again["row"]["trials_used"] > first["row"]["trials_used"]
    run_specs([secondary()], workers=1, progress=False)
    rerun = ControllerNetwork.load(tmp_path / "secondary" / "best.npz")
    assert rerun.metadata["primary_digest"] == network_digest(after)
    # A longer polish continues the finished one, to the network a 5-generation polish finds.
    longer = run_specs([primary(**{**polish, "polish_generations": 5})], workers=1, progress=False)
    assert longer[0]["history"] == first["history"]
    polished = ControllerNetwork.load(primary_npz)
    assert polished.metadata["polish"]["polish_generations"] == 5
    rows = (tmp_path / "primary" / "polish_history.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["0", "1", "2", "3", "4", "5"]
    fresh_spec = RunSpec(
        "p", 1, primary(**{**polish, "polish_generations": 5}).config, tmp_path / "f"
    )
    run_specs([fresh_spec], workers=1, progress=False)
    fresh = ControllerNetwork.load(tmp_path / "f" / "best.npz")
    assert network_digest(fresh) == network_digest(polished)
    # Another polish setting re-polishes SANE's finished champion (its old polish is dropped).
    other = {**polish, "polish_generations": 5, "polish_sigma": 0.5}
    run_specs([primary(**other)], workers=1, progress=False)
    assert ControllerNetwork.load(primary_npz).metadata["polish"]["polish_sigma"] == 0.5


def test_a_run_killed_in_its_reflex_is_not_read_as_finished(tmp_path, monkeypatch) -> None:
    """A reflex added to a finished run, killed before it ends, is run again by the next sweep:
    the old final report does not pass for the new network's."""
    from oscar_kit.network import ControllerNetwork
    from oscar_kit.sweep import RunSpec, run_specs

    def spec(**extra: object) -> RunSpec:
        return RunSpec("p", 2, config_from_dict({**TINY, "seed": 2, **extra}), tmp_path / "p")

    first = run_specs([spec()], workers=1, progress=False)[0]
    reflex = {
        "reflex_generations": 4,
        "reflex_sensors": "paper_camera",
        "polish_trials": 4,
        "polish_popsize": 4,
        "polish_select_trials": 10,
        "polish_select_every": 2,
    }
    run = EvolutionRun.run

    def killed(self, *args, **kwargs):  # a stand-in for a run killed in its reflex
        run(self, *args, **{**kwargs, "stop_after": 3})
        raise KeyboardInterrupt

    monkeypatch.setattr(EvolutionRun, "run", killed)
    with pytest.raises(KeyboardInterrupt):
        run_specs([spec(**reflex)], workers=1, progress=False)
    monkeypatch.setattr(EvolutionRun, "run", run)
    assert not (tmp_path / "p" / "final_report.json").exists()
    again = run_specs([spec(**reflex)], workers=1, progress=False)[0]
    best = ControllerNetwork.load(tmp_path / "p" / "best.npz")
    assert best.metadata["reflex"]["reflex_generations"] == 4
    assert best.layout.name == "paper_camera"
    assert again["history"] == first["history"]  # SANE's part was resumed


def test_a_copied_reproduction_folder_is_read_back(tmp_path) -> None:
    """A secondary run copied with its primary to another folder is the same run (its primary
    is checked by digest, not by path): read back, not refused or re-run."""
    import shutil

    from oscar_kit.sweep import RunSpec, run_specs

    def specs(root):
        primary = RunSpec("p", 3, config_from_dict({**TINY, "seed": 3}), root / "p")
        cfg = {**TINY, "seed": 3, "stage": "secondary", "primary_path": str(root / "p/best.npz")}
        return primary, RunSpec("s", 3, config_from_dict(cfg), root / "s")

    first = run_specs(list(specs(tmp_path / "a")), workers=1, progress=False)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    stamp = (tmp_path / "b" / "s" / "best.npz").stat().st_mtime_ns
    again = run_specs(list(specs(tmp_path / "b")), workers=1, progress=False)
    assert [r["row"] for r in again] == [r["row"] for r in first]
    assert (tmp_path / "b" / "s" / "best.npz").stat().st_mtime_ns == stamp  # not re-run
