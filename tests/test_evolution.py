"""Evolution runs: histories, checkpoints, exact resume, the secondary stage, the CLI."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys

import cma
import numpy as np
import pytest

from oscar_kit.errors import FileFormatError, InvalidArgument, UnknownName
from oscar_kit.evolution import HISTORY_COLUMNS, EvolutionConfig, EvolutionRun, generations_to
from oscar_kit.network import ControllerNetwork
from oscar_kit.sane import SANEParams

SMALL = SANEParams(n_neurons=80, n_blueprints=20, n_hidden=16, n_genes=12)


def _config(**kw) -> EvolutionConfig:
    base = dict(generations=6, seed=3, params=SMALL, checkpoint_every=2, final_protocol=False)
    base.update(kw)
    return EvolutionConfig(**base)


def _strip(history):
    return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in history]


def test_history_files_and_best(robot, tmp_path) -> None:
    result = EvolutionRun(_config(), tmp_path / "run", robot=robot, progress=False).run()
    assert len(result.history) == 6
    assert set(result.history[0]) == set(HISTORY_COLUMNS)
    best_so_far = [r["best_so_far_mean_distance_cm"] for r in result.history]
    assert all(b <= a for a, b in itertools.pairwise(best_so_far))
    assert min(r["test_mean_distance_cm"] for r in result.history) == best_so_far[-1]
    assert result.history[-1]["evaluations"] == 6 * (20 + 50)
    for name in ("best.npz", "history.csv", "history.json", "checkpoint.npz", "config.json"):
        assert (tmp_path / "run" / name).is_file()
    best = ControllerNetwork.load(tmp_path / "run" / "best.npz")
    assert best.stage == "primary" and best.metadata["seed"] == 3
    assert best.metadata["provenance"]["git"]
    packages = best.metadata["provenance"]["packages"]
    assert packages["numpy"] == np.__version__ and packages["cma"] == cma.__version__
    assert json.loads((tmp_path / "run" / "history.json").read_text())[0]["generation"] == 0
    # The best network's recorded test numbers are reproducible from the saved file.
    run = EvolutionRun(_config(), tmp_path / "other", robot=robot, progress=False)
    tested = run.test(best)
    assert float(tested.final_distance_cm.mean()) == pytest.approx(best_so_far[-1], abs=1e-12)


def test_same_seed_identical_history_and_resume_is_exact(robot, tmp_path) -> None:
    full = EvolutionRun(_config(), tmp_path / "a", robot=robot, progress=False).run()
    again = EvolutionRun(_config(), tmp_path / "b", robot=robot, progress=False).run()
    assert _strip(full.history) == _strip(again.history)
    assert full.state.equals(again.state)
    # Killed after 3 generations (a checkpoint at generation 3), then resumed.
    killed = EvolutionRun(_config(), tmp_path / "c", robot=robot, progress=False)
    partial = killed.run(stop_after=3)
    assert len(partial.history) == 3
    resumed = EvolutionRun(_config(), tmp_path / "c", robot=robot, progress=False).run(resume=True)
    assert _strip(resumed.history) == _strip(full.history)
    assert resumed.state.equals(full.state)
    assert np.array_equal(resumed.best.weights, full.best.weights)
    other = EvolutionRun(_config(seed=4), tmp_path / "d", robot=robot, progress=False).run()
    assert _strip(other.history) != _strip(full.history)


def test_a_resumed_run_records_the_command_that_started_it_and_each_resume(robot, tmp_path) -> None:
    out = tmp_path / "run"
    EvolutionRun(_config(), out, robot=robot, progress=False, command="first").run(stop_after=2)
    for command in ("second", "third"):
        run = EvolutionRun(_config(), out, robot=robot, progress=False, command=command)
        result = run.run(resume=True, stop_after=2 if command == "second" else None)
    provenance = result.best.metadata["provenance"]
    assert provenance["command"] == "first" and "started_by" not in provenance
    assert [c["command"] for c in provenance["resumed_by"]] == ["second", "third"]
    assert all(len(c["git"]) == 40 for c in provenance["resumed_by"])
    saved = ControllerNetwork.load(out / "best.npz").metadata["provenance"]
    assert saved == provenance
    # A fresh run records itself alone; a run resumed from a checkpoint that predates the
    # record says its first command is unknown.
    fresh = EvolutionRun(_config(), tmp_path / "fresh", robot=robot, progress=False, command="x")
    assert "resumed_by" not in fresh.run().best.metadata["provenance"]
    (out / "commands.json").unlink()
    run = EvolutionRun(_config(), out, robot=robot, progress=False, command="fourth")
    provenance = run.run(resume=True).best.metadata["provenance"]
    assert provenance["command"] == "fourth" and "not recorded" in provenance["started_by"]
    (out / "commands.json").write_text("{")
    with pytest.raises(FileFormatError, match="commands.json"):
        EvolutionRun(_config(), out, robot=robot, progress=False).run(resume=True)


def test_resume_refuses_another_run(robot, tmp_path) -> None:
    EvolutionRun(_config(), tmp_path / "a", robot=robot, progress=False).run(stop_after=2)
    with pytest.raises(InvalidArgument, match="belongs to another run"):
        EvolutionRun(_config(seed=9), tmp_path / "a", robot=robot, progress=False).run(resume=True)


def test_secondary_stage_starts_after_the_primary(robot, tmp_path) -> None:
    primary = EvolutionRun(
        _config(generations=2), tmp_path / "p", robot=robot, progress=False
    ).run()
    cfg = _config(stage="secondary", generations=2, primary_path=str(tmp_path / "p" / "best.npz"))
    run = EvolutionRun(cfg, tmp_path / "s", robot=robot, progress=False)
    result = run.run()
    assert result.best.stage == "secondary" and result.best.step_limit_deg == 1.0
    # Secondary test distances are those of primary-then-secondary.
    prim_only = run.test(primary.best)
    assert len(prim_only.score) == 50
    with pytest.raises(InvalidArgument, match="primary_path"):
        EvolutionConfig(stage="secondary")


def test_generations_to() -> None:
    rows = [
        {"best_so_far_mean_distance_cm": d, "generation": g} for g, d in enumerate([30, 12, 9, 8])
    ]
    assert generations_to(rows, 10.0) == 2
    assert generations_to(rows, 5.0) is None


def test_cli_evolve_and_resume(tmp_path) -> None:
    out = tmp_path / "cli"
    cmd = [
        sys.executable,
        "-m",
        "oscar_kit.cli",
        "evolve",
        "--generations",
        "2",
        "--seed",
        "1",
        "--out",
        str(out),
        # The default recipe's stages, on a small budget.
        "--set",
        "polish_generations=2,polish_trials=6,polish_popsize=4,polish_select_trials=20,"
        "polish_select_every=1,reflex_generations=2",
        "--json",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=600)
    summary = json.loads(result.stdout)
    assert summary["best_generation"] in (0, 1)
    assert (out / "polish_history.csv").is_file() and (out / "reflex_history.csv").is_file()
    assert summary["final_report"]["n_trials"] == 587
    again = subprocess.run(
        [*cmd, "--resume"], capture_output=True, text=True, check=True, timeout=600
    )
    assert json.loads(again.stdout)["best_generation"] == summary["best_generation"]
    bad = subprocess.run([*cmd[:-1], "--stage", "secondary"], capture_output=True, text=True)
    assert bad.returncode == 2 and "primary_path" in bad.stderr


def test_joint_limit_rule_is_part_of_the_run(robot, tmp_path) -> None:
    assert _config().joint_limits == "saturate"  # the default rule
    ending = EvolutionRun(
        _config(joint_limits="end"), tmp_path / "end", robot=robot, progress=False
    ).run()
    saturating = EvolutionRun(_config(), tmp_path / "sat", robot=robot, progress=False).run()
    assert _strip(saturating.history) != _strip(ending.history)
    assert saturating.best.metadata["joint_limits"] == "saturate"
    assert saturating.best.joint_limits == "saturate" and ending.best.joint_limits == "end"
    saved = json.loads((tmp_path / "sat" / "config.json").read_text())
    assert saved["joint_limits"] == "saturate"
    # A run saved before the rule existed ran under the strict rule, its only one then.
    legacy = {k: v for k, v in _config().to_dict().items() if k != "joint_limits"}
    assert _config(joint_limits="end").same_run(legacy) and not _config().same_run(legacy)
    with pytest.raises(UnknownName, match="valid joint-limit rules are"):
        _config(joint_limits="clip")


def test_network_scales_fold_into_the_weights_and_survive_a_file(tmp_path) -> None:
    rng = np.random.default_rng(4)
    labels, weights = rng.integers(0, 16, (16, 12)), rng.normal(0, 2, (16, 12))
    plain = ControllerNetwork(labels, weights)
    scaled = ControllerNetwork(labels, weights, input_scale=0.1, output_scale=0.25)
    x = rng.normal(0, 5, 9)
    # The scales act as "inputs x 0.1" and "hidden-to-output weights x 0.25".
    hidden = 0.5 * (1 + np.tanh(0.5 * (plain.w_in @ (0.1 * x))))
    out = 0.25 * plain.w_out @ hidden
    out[1:6:2] = 0.5 * (1 + np.tanh(0.5 * out[1:6:2]))
    np.testing.assert_allclose(scaled.outputs(x), out, rtol=1e-12)
    again = ControllerNetwork.load(scaled.save(tmp_path / "n.npz"))
    assert (again.input_scale, again.output_scale) == (0.1, 0.25)
    np.testing.assert_array_equal(again.w_in, scaled.w_in)
    assert again.joint_limits == "end"  # no recorded rule: evolved before it existed
    with pytest.raises(InvalidArgument, match="input_scale must be a finite number > 0"):
        ControllerNetwork(labels, weights, input_scale=0.0)


def test_training_trials_per_network_and_common_trials(robot, tmp_path) -> None:
    from oscar_kit.evolution import training_trials

    run = EvolutionRun(_config(trials_per_network=3), tmp_path / "k", robot=robot, progress=False)
    trials = training_trials(robot, run.config, 0, run.runner)
    assert len(trials) == 20 * 3
    # The first trial of each network is the paper's single trial (the same stream).
    one = EvolutionRun(_config(), tmp_path / "one", robot=robot, progress=False)
    single = training_trials(robot, one.config, 0, one.runner)
    np.testing.assert_array_equal(trials.start_q[::3], single.start_q)
    assert len({tuple(t) for t in trials.target}) > 20
    common = EvolutionRun(
        _config(trials_per_network=3, common_trials=True),
        tmp_path / "c",
        robot=robot,
        progress=False,
    )
    shared = training_trials(robot, common.config, 0, common.runner)
    np.testing.assert_array_equal(shared.start_q[:3], shared.start_q[3:6])  # same for all
    assert len({tuple(t) for t in shared.target}) <= 3
    result = common.run()
    assert result.history[0]["evaluations"] == 20 * 3 + 50


def test_fitness_rules(robot, tmp_path) -> None:
    from oscar_kit.evolution import Outcomes

    run = EvolutionRun(
        _config(trials_per_network=2, fitness="log_distance", collision_penalty=0.5),
        tmp_path / "f",
        robot=robot,
        progress=False,
    )
    outcomes = Outcomes(
        score=np.array([0.9, 0.5, 0.0, -1.0]),
        final_distance_cm=np.array([9.0, 49.0, 3.0, 20.0]),
        outcome=np.array([3, 2, 0, 3]),  # max_moves, collision, stopped, max_moves
        moves=np.zeros(4, np.int64),
        final_q=np.zeros((4, 6)),
        start_distance_cm=np.array([99.0, 99.0, 3.0, 10.0]),
    )
    expected = [
        (np.log(100 / 10) + np.log(100 / 50) - 0.5) / 2,
        (0.0 + np.log(11 / 21)) / 2,
    ]
    np.testing.assert_allclose(run.fitness(outcomes), expected, rtol=1e-12)
    paper = EvolutionRun(_config(trials_per_network=2), tmp_path / "p", robot=robot, progress=False)
    np.testing.assert_allclose(paper.fitness(outcomes), [0.7, -0.5])
    # A collision voids the trial's progress (the collided trial, 0.5, counts 0).
    voids = EvolutionRun(
        _config(trials_per_network=2, collision_voids=True),
        tmp_path / "v",
        robot=robot,
        progress=False,
    )
    np.testing.assert_allclose(voids.fitness(outcomes), [0.45, -0.5])
    # fitness_eps_cm: the distance added at both ends of the log-distance fitness.
    eps10 = EvolutionRun(
        _config(trials_per_network=2, fitness="log_distance", fitness_eps_cm=10),
        tmp_path / "e",
        robot=robot,
        progress=False,
    )
    np.testing.assert_allclose(
        eps10.fitness(outcomes),
        [(np.log(109 / 19) + np.log(109 / 59)) / 2, (0.0 + np.log(20 / 30)) / 2],
        rtol=1e-12,
    )
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(InvalidArgument, match="fitness_eps_cm"):
            _config(fitness_eps_cm=bad)
    with pytest.raises(InvalidArgument, match="collision_voids"):
        _config(collision_voids=1)
    with pytest.raises(UnknownName, match="fitness rule"):
        _config(fitness="distance")
    with pytest.raises(InvalidArgument, match="collision_penalty"):
        _config(collision_penalty=-1.0)
    with pytest.raises(InvalidArgument, match="trials_per_network"):
        _config(trials_per_network=0)


def test_validation_selection_keeps_the_test_set_for_reporting(robot, tmp_path) -> None:
    result = EvolutionRun(
        _config(select_on="validation", input_scale=0.1, output_scale=0.5),
        tmp_path / "v",
        robot=robot,
        progress=False,
    ).run()
    meta = result.best.metadata
    assert {"validation_mean_distance_cm", "mean_distance_cm"} <= set(meta["test"])
    assert (result.best.input_scale, result.best.output_scale) == (0.1, 0.5)
    assert meta["input_scale"] == 0.1 and meta["output_scale"] == 0.5
    # Each generation's champion also ran the 50 validation trials.
    assert result.history[-1]["evaluations"] == 6 * (20 + 50 + 50)


def test_blocked_trials_put_the_box_in_the_way(robot, tmp_path) -> None:
    from oscar_kit.evolution import box_in_the_way, training_trials

    config = _config(common_trials=True, trials_per_network=6, blocked_trials=4)
    run = EvolutionRun(config, tmp_path / "b", robot=robot, progress=False)
    trials = training_trials(robot, config, 0, run.runner)
    blocked = [
        box_in_the_way(robot, run.runner.task(int(k), 5.0), q, t)
        for k, q, t in zip(trials.placement[:6], trials.start_q[:6], trials.target[:6], strict=True)
    ]
    assert blocked[:4] == [True] * 4
    # The trials without the requirement are the common trials of the plain draw.
    plain = training_trials(robot, _config(common_trials=True, trials_per_network=6), 0, run.runner)
    np.testing.assert_array_equal(trials.start_q[4:6], plain.start_q[4:6])
    with pytest.raises(InvalidArgument, match="blocked_trials needs common_trials"):
        _config(blocked_trials=1)
    with pytest.raises(InvalidArgument, match="blocked_trials needs"):
        _config(common_trials=True, trials_per_network=2, blocked_trials=3)
