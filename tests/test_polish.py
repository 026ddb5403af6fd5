"""The CMA-ES polish stage: exact resume, the kept network, clear errors."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from oscar_kit.errors import InvalidArgument
from oscar_kit.evolution import EvolutionConfig, EvolutionRun
from oscar_kit.evolution.polish import Polish, polish_trials, selection_trials
from oscar_kit.evolution.trials import moves_needed
from oscar_kit.ik import ElbowArmIK
from oscar_kit.network import ControllerNetwork
from oscar_kit.sane import SANEParams
from oscar_kit.task import OUTCOMES


def _config(**changes: object) -> EvolutionConfig:
    base: dict[str, object] = {
        "generations": 2,
        "seed": 3,
        "params": SANEParams(n_neurons=80, n_blueprints=10),
        "output_scale": 0.1,
        "common_trials": True,
        "trials_per_network": 2,
        "fitness": "log_distance",
        "polish_generations": 12,
        "polish_trials": 12,
        "polish_popsize": 6,
        "polish_select_trials": 40,
        "polish_select_every": 4,
        "final_protocol": False,
    }
    base.update(changes)
    return EvolutionConfig(**base)  # type: ignore[arg-type]


def test_polish_resumes_bit_for_bit(robot, tmp_path):
    whole = EvolutionRun(_config(), tmp_path / "whole", robot=robot, progress=False).run()
    killed = EvolutionRun(_config(), tmp_path / "killed", robot=robot, progress=False)
    # 2 SANE generations, then 7 of the 12 polish generations (checkpointed at 4).
    assert killed.run(stop_after=9).final_report is None
    assert not (tmp_path / "killed" / "best.npz").exists()
    with (tmp_path / "killed" / "polish_checkpoint.pkl").open("rb") as fh:
        assert pickle.load(fh)["generation"] == 4
    resumed = EvolutionRun(_config(), tmp_path / "killed", robot=robot, progress=False)
    again = resumed.run(resume=True)
    np.testing.assert_array_equal(again.best.weights, whole.best.weights)
    np.testing.assert_array_equal(again.best.labels, whole.best.labels)
    assert again.best.metadata["polish"] == whole.best.metadata["polish"]
    saved = ControllerNetwork.load(tmp_path / "killed" / "best.npz")
    np.testing.assert_array_equal(saved.weights, whole.best.weights)


def test_polish_keeps_the_connections_and_never_selects_worse(robot, tmp_path):
    cfg = _config()
    result = EvolutionRun(cfg, tmp_path / "run", robot=robot, progress=False).run()
    sane = ControllerNetwork.load(tmp_path / "run" / "sane_best.npz")
    np.testing.assert_array_equal(result.best.labels, sane.labels)
    run = EvolutionRun(cfg, tmp_path / "other", robot=robot, progress=False)
    polish = Polish(cfg, run.runner, sane, run.fitness, tmp_path / "other")
    start = polish.select_score(sane.weights.ravel())
    kept = polish.select_score(result.best.weights.ravel())
    assert not start.better_than(kept)
    selection = result.best.metadata["polish"]["selection"]
    assert kept.pct_within == pytest.approx(selection["best_select_pct_within"])
    assert kept.mean_distance_cm == pytest.approx(selection["best_select_mean_distance_cm"])
    # The selection trials are training targets, drawn once per run from the run's seed.
    trials = selection_trials(cfg, run.runner)
    assert len(trials) == cfg.polish_select_trials
    again = selection_trials(cfg, run.runner)
    np.testing.assert_array_equal(trials.start_q, again.start_q)


def test_polish_checkpoint_of_other_settings_is_refused(robot, tmp_path):
    run = EvolutionRun(_config(), tmp_path / "run", robot=robot, progress=False)
    run.run(stop_after=6)
    other = EvolutionRun(_config(polish_sigma=0.5), tmp_path / "run", robot=robot, progress=False)
    with pytest.raises(InvalidArgument, match="other polish settings"):
        other.run(resume=True)


def test_a_checkpoint_from_before_a_polish_knob_existed_resumes(robot, tmp_path):
    # A checkpoint written before polish_far existed lacks it: it was made with the value the
    # knob then had (no far draws), so it continues, bit for bit.
    whole = EvolutionRun(_config(), tmp_path / "whole", robot=robot, progress=False).run()
    EvolutionRun(_config(), tmp_path / "old", robot=robot, progress=False).run(stop_after=6)
    path = tmp_path / "old" / "polish_checkpoint.pkl"
    with path.open("rb") as fh:
        state = pickle.load(fh)
    for key in ("polish_far", "polish_far_moves"):
        del state["settings"][key]
    with path.open("wb") as fh:
        pickle.dump(state, fh)
    again = EvolutionRun(_config(), tmp_path / "old", robot=robot, progress=False)
    np.testing.assert_array_equal(again.run(resume=True).best.weights, whole.best.weights)
    far = EvolutionRun(_config(polish_far=0.5), tmp_path / "old", robot=robot, progress=False)
    with pytest.raises(InvalidArgument, match="other polish settings"):
        far.run(resume=True)


def test_a_finished_polish_continues_into_a_longer_one_bit_for_bit(robot, tmp_path):
    whole = EvolutionRun(_config(), tmp_path / "whole", robot=robot, progress=False).run()
    EvolutionRun(
        _config(polish_generations=8), tmp_path / "short", robot=robot, progress=False
    ).run()
    longer = EvolutionRun(_config(), tmp_path / "short", robot=robot, progress=False)
    again = longer.run(resume=True)
    np.testing.assert_array_equal(again.best.weights, whole.best.weights)
    assert again.best.metadata["polish"] == whole.best.metadata["polish"]
    with (tmp_path / "short" / "polish_checkpoint.pkl").open("rb") as fh:
        state = pickle.load(fh)
    assert state["generation"] == 12
    assert state["settings"]["polish_generations"] == 12


def test_a_killed_polish_resumes_into_a_longer_one_bit_for_bit(robot, tmp_path):
    whole = EvolutionRun(
        _config(polish_generations=16), tmp_path / "w", robot=robot, progress=False
    )
    expected = whole.run()
    killed = EvolutionRun(_config(), tmp_path / "k", robot=robot, progress=False)
    assert killed.run(stop_after=9).final_report is None  # polish checkpointed at 4 of 12
    longer = EvolutionRun(
        _config(polish_generations=16), tmp_path / "k", robot=robot, progress=False
    )
    again = longer.run(resume=True)
    np.testing.assert_array_equal(again.best.weights, expected.best.weights)
    assert again.best.metadata["polish"] == expected.best.metadata["polish"]


@pytest.mark.parametrize("longer", [12, 6])
def test_a_polish_does_not_continue_from_a_longer_or_unselected_one(robot, tmp_path, longer):
    # 10 finished polish generations (10 is no selection point of every 4) do not run on into
    # 12, nor back into 6: both are other searches.
    EvolutionRun(
        _config(polish_generations=10), tmp_path / "run", robot=robot, progress=False
    ).run()
    other = _config(polish_generations=longer)
    with pytest.raises(InvalidArgument, match="continues into a longer one only"):
        EvolutionRun(other, tmp_path / "run", robot=robot, progress=False).run(resume=True)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("polish_generations", -1, "polish_generations must be an integer >= 0"),
        ("polish_trials", 0, "polish_trials must be a positive integer"),
        ("polish_popsize", 1, "polish_popsize must be an integer >= 2"),
        ("polish_sigma", 0.0, "polish_sigma must be a finite number > 0"),
        ("polish_sigma", float("nan"), "polish_sigma must be a finite number > 0"),
        ("polish_select_every", True, "polish_select_every must be a positive integer"),
        ("polish_far", 1.5, r"polish_far must be a share in \[0, 1\]"),
        ("polish_far", -0.1, "polish_far must be a finite number >= 0"),
        ("polish_far_moves", 0, "polish_far_moves must be a positive integer"),
    ],
)
def test_bad_polish_settings_are_refused(field, value, message):
    with pytest.raises(InvalidArgument, match=message):
        _config(**{field: value})


def test_a_secondary_is_polished_on_the_1cm_criterion(robot, tmp_path):
    first = EvolutionRun(_config(polish_generations=0), tmp_path / "p", robot=robot, progress=False)
    first.run()
    cfg = _config(stage="secondary", primary_path=str(tmp_path / "p" / "best.npz"))
    run = EvolutionRun(cfg, tmp_path / "s", robot=robot, progress=False)
    result = run.run()
    assert result.best.stage == "secondary" and "polish" in result.best.metadata
    # The kept share, recomputed by hand: primary then secondary on the selection trials.
    trials = selection_trials(cfg, run.runner)
    out = run.runner.run_matrices(result.best.w_in, result.best.w_out, trials, "secondary")
    within = (out.final_distance_cm < 1.0) & (out.outcome != OUTCOMES.index("collision"))
    selection = result.best.metadata["polish"]["selection"]
    assert 100.0 * within.mean() == pytest.approx(selection["best_select_pct_within"])


def test_far_polish_trials_are_natural_draws_then_long_turns(robot, tmp_path):
    # polish_far: the first trials are the natural ones, bit for bit; the rest are the first
    # later candidates needing polish_far_moves full-step moves, counted here again by hand.
    far = _config(polish_trials=40, polish_far=0.5, polish_far_moves=20)
    run = EvolutionRun(far, tmp_path / "far", robot=robot, progress=False)
    natural = polish_trials(_config(polish_trials=40), run.runner, 5)
    trials = polish_trials(far, run.runner, 5)
    assert len(trials) == 40
    np.testing.assert_array_equal(trials.start_q[:20], natural.start_q[:20])
    np.testing.assert_array_equal(trials.target[:20], natural.target[:20])
    ik = ElbowArmIK(robot)
    step = np.radians(5.0)
    for q, target in zip(trials.start_q[20:], trials.target[20:], strict=True):
        travel = min(np.max(np.abs(s - q[:3])) for s in ik.solutions(target))
        assert np.ceil(travel / step) >= 20
    counts = moves_needed(ik, natural)
    assert 0 < np.count_nonzero(counts >= 20) < 40  # natural draws mix both kinds
    again = polish_trials(far, run.runner, 5)
    np.testing.assert_array_equal(again.start_q, trials.start_q)
    run.close()


def test_far_polish_trials_are_for_the_primary_only(tmp_path):
    with pytest.raises(InvalidArgument, match="polish_far .* must be 0 for the secondary"):
        _config(stage="secondary", primary_path=str(tmp_path / "p.npz"), polish_far=0.3)


def test_the_polish_penalty_costs_each_candidate_its_collided_share(robot, tmp_path):
    """``polish_penalty`` lowers a candidate's fitness by the penalty times its share of
    collided trials, on the same trials as without it; the reflex keeps its own penalty."""
    from oscar_kit.evolution.reflex import Reflex

    run = EvolutionRun(_config(), tmp_path / "run", robot=robot, progress=False)
    result = run.run()
    start = ControllerNetwork.load(tmp_path / "run" / "sane_best.npz")
    plain = Polish(_config(), run.runner, start, run.fitness, tmp_path / "a")
    cfg = _config(polish_penalty=2.5)
    penalised = Polish(cfg, run.runner, start, run.fitness, tmp_path / "b")
    rng = np.random.default_rng(0)
    points = plain.start_point() + 3.0 * rng.normal(size=(6, plain.start_point().size))
    trials = plain.trials(1)
    w_in, w_out = plain._matrices(points)
    n = len(trials)
    rows, tiled = np.repeat(np.arange(6), n), np.tile(np.arange(n), 6)
    batch = type(trials)(trials.placement[tiled], trials.start_q[tiled], trials.target[tiled])
    out = run.runner.run_matrices(w_in[rows], w_out[rows], batch, "primary")
    collided = (out.outcome == OUTCOMES.index("collision")).reshape(6, n).mean(axis=1)
    assert collided.any(), "no candidate collided: the test would not see the penalty"
    np.testing.assert_allclose(
        penalised._evaluate(points, 1), plain._evaluate(points, 1) - 2.5 * collided, atol=1e-12
    )
    reflex_cfg = _config(polish_penalty=2.5, reflex_generations=4, reflex_penalty=0.75)
    reflex = Reflex(reflex_cfg, run.runner, result.best, run.fitness, tmp_path / "c")
    assert reflex.penalty == 0.75
    with pytest.raises(InvalidArgument, match="polish_penalty must be a finite number >= 0"):
        _config(polish_penalty=-1.0)


def test_the_dense_polish_starts_from_the_same_network_and_may_grow_connections(robot, tmp_path):
    """``polish_dense`` writes the start network with one gene per unit: the same weight
    matrices (so the same first selection score), every weight a search coordinate, the
    connections SANE left out at 0; the polished network may use them."""
    result = EvolutionRun(
        _config(polish_dense=True), tmp_path / "run", robot=robot, progress=False
    ).run()
    sane = ControllerNetwork.load(tmp_path / "run" / "sane_best.npz")
    run = EvolutionRun(_config(), tmp_path / "other", robot=robot, progress=False)
    sparse = Polish(_config(), run.runner, sane, run.fitness, tmp_path / "a")
    dense = Polish(_config(polish_dense=True), run.runner, sane, run.fitness, tmp_path / "b")
    n_units = sane.n_inputs + 7
    assert dense.start_point().size == 16 * n_units
    assert sparse.start_point().size == sane.weights.size < 16 * n_units
    np.testing.assert_array_equal(dense.start.w_in, sane.w_in)
    np.testing.assert_array_equal(dense.start.w_out, sane.w_out)
    assert dense.select_score(dense.start_point()) == sparse.select_score(sparse.start_point())
    # Units no gene of a neuron names start at exactly 0 in the dense start.
    missing = np.array([[u not in row for u in range(n_units)] for row in sane.labels])
    assert missing.any(), "SANE's network uses every connection: the test would see nothing"
    assert np.all(dense.start.weights[missing] == 0.0)
    assert result.best.labels.shape == (16, n_units)
    assert result.best.metadata["polish"]["kept_generation"] > 0, "the polish kept its start"
    assert np.any(result.best.weights[missing] != 0.0)
    with pytest.raises(InvalidArgument, match="polish_dense must be True or False"):
        _config(polish_dense="yes")


def test_a_run_evolved_under_a_shorter_budget_records_the_tasks(robot, tmp_path):
    """``evolve_moves=30`` evolves exactly as a run of 30-move trials (SANE, the polish and the
    reflex: training, selection and tests), but its networks record the task's 40 moves, and
    its final protocol runs them there."""
    from oscar_kit.rollout.evaluate import evaluate_networks

    stages = {"reflex_generations": 4, "reflex_sensors": "paper_camera", "final_protocol": True}
    short = EvolutionRun(
        _config(max_moves=30, **stages), tmp_path / "short", robot=robot, progress=False
    ).run()
    evolved = EvolutionRun(
        _config(evolve_moves=30, **stages), tmp_path / "evolved", robot=robot, progress=False
    ).run()
    strip = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in short.history]
    assert strip == [{k: v for k, v in r.items() if k != "wall_time_s"} for r in evolved.history]
    for name in ("polish_history.csv", "reflex_history.csv"):
        a, b = (
            [row.rsplit(",", 1)[0] for row in (tmp_path / run / name).read_text().splitlines()]
            for run in ("short", "evolved")
        )
        assert a == b and a[0].endswith("sigma")  # all but the last column, wall_time_s
    assert np.array_equal(short.best.weights, evolved.best.weights)
    assert short.best.rules.max_moves == 30 and evolved.best.rules.max_moves == 40
    saved = ControllerNetwork.load(tmp_path / "evolved" / "best.npz")
    assert saved.rules.max_moves == 40
    at40 = evaluate_networks(short.best, robot=robot, max_moves=40)
    assert evolved.final_report is not None and short.final_report is not None
    assert evolved.final_report.to_dict()["mean_final_distance_cm"] == pytest.approx(
        at40.mean_final_distance_cm, rel=1e-12
    )
    assert short.final_report.mean_final_distance_cm != pytest.approx(
        at40.mean_final_distance_cm, rel=1e-6
    )
    for bad in (0, 2.5, True):
        with pytest.raises(InvalidArgument, match="evolve_moves"):
            _config(evolve_moves=bad)
    with pytest.raises(InvalidArgument, match="evolve_moves"):
        _config(evolve_moves=30, stage="secondary", primary_path="p.npz")
