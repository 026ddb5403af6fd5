"""The reflex stage: free space left alone, exact resume, the kept network, clear errors."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from oscar_kit.errors import InvalidArgument, OscarError
from oscar_kit.evolution import EvolutionConfig, EvolutionRun
from oscar_kit.evolution.reflex import Reflex
from oscar_kit.network import ControllerNetwork, forward
from oscar_kit.sane import SANEParams
from oscar_kit.world.layout import get_layout


def _config(**changes: object) -> EvolutionConfig:
    base: dict[str, object] = {
        "generations": 2,
        "seed": 5,
        "params": SANEParams(n_neurons=80, n_blueprints=10),
        "output_scale": 0.1,
        "common_trials": True,
        "trials_per_network": 2,
        "fitness": "log_distance",
        "polish_generations": 4,
        "polish_trials": 10,
        "polish_popsize": 6,
        "polish_select_trials": 40,
        "polish_select_every": 4,
        "reflex_generations": 8,
        "reflex_sensors": "paper_camera",
        "final_protocol": False,
    }
    base.update(changes)
    return EvolutionConfig(**base)  # type: ignore[arg-type]


def _network(seed: int, sensors: str = "paper") -> ControllerNetwork:
    rng = np.random.default_rng(seed)
    n_inputs = get_layout(sensors).n_inputs
    return ControllerNetwork.from_matrices(
        rng.normal(size=(16, n_inputs)),
        rng.normal(size=(7, 16)),
        "primary",
        {"sensors": get_layout(sensors).to_dict()},
    )


def _inputs(rng: np.random.Generator, clear: float, n: int = 50) -> np.ndarray:
    """Observations with random offsets [cm] and every sensor reading ``clear``."""
    offsets = rng.uniform(-10.0, 10.0, size=(n, 3))
    return np.concatenate([offsets, np.full((n, 6), clear)], axis=1)


@pytest.mark.parametrize(("sensors", "clear"), [("paper", 10.0), ("paper_proximity", 0.0)])
def test_free_space_is_left_alone(robot, tmp_path, sensors, clear):
    """Wherever no sensor sees anything, every reflex candidate computes what the start
    network computes; where one does, it may differ."""
    start = _network(1, sensors)
    cfg = _config(sensors=sensors, reflex_sensors=None)
    run = EvolutionRun(cfg, tmp_path, robot=robot, progress=False)
    reflex = Reflex(cfg, run.runner, start, run.fitness, tmp_path)
    rng = np.random.default_rng(2)
    points = reflex.start_point() + rng.normal(size=(5, reflex.start_point().size))
    w_in, w_out = reflex._matrices(points)
    free = _inputs(rng, clear)
    seen = free.copy()
    seen[:, 4] = 3.0 if sensors == "paper" else 7.0  # the front sensor 3 cm from a box
    for i in range(len(points)):
        np.testing.assert_allclose(
            forward(w_in[i], w_out[i], free), forward(start.w_in, start.w_out, free), atol=1e-12
        )
        assert not np.allclose(
            forward(w_in[i], w_out[i], seen), forward(start.w_in, start.w_out, seen)
        )
    # Under the paper's reading each unit's sensor weights keep their sum; under proximity
    # nothing constrains them, and the offset and output weights never change.
    sensor = reflex.sensor_weights(points)
    sums = sensor.sum(axis=2)
    if sensors == "paper":
        np.testing.assert_allclose(sums, np.broadcast_to(start.w_in[:, 3:].sum(axis=1), sums.shape))
    else:
        assert not np.allclose(sums, start.w_in[:, 3:].sum(axis=1))
    np.testing.assert_array_equal(w_in[:, :, :3], np.broadcast_to(start.w_in[:, :3], (5, 16, 3)))
    np.testing.assert_array_equal(w_out, np.broadcast_to(start.w_out, w_out.shape))


@pytest.mark.parametrize(
    ("reflex_sensors", "clear"), [("camera_20cm", 20.0), ("camera_30cm", 30.0)]
)
def test_a_longer_range_leaves_free_space_alone(robot, tmp_path, reflex_sensors, clear):
    """Sensors that see farther read their range when clear: the reflex scales the sensor
    weights by the ratio of the ranges, so every candidate computes in free space what the
    10 cm start network computes there."""
    start = _network(4)
    cfg = _config(reflex_sensors=reflex_sensors)
    run = EvolutionRun(cfg, tmp_path, robot=robot, progress=False)
    reflex = Reflex(cfg, run.runner, start, run.fitness, tmp_path)
    assert reflex.runner.rules.sensors.range_cm == clear
    rng = np.random.default_rng(6)
    points = reflex.start_point() + rng.normal(size=(4, reflex.start_point().size))
    w_in, w_out = reflex._matrices(np.concatenate([reflex.start_point()[None], points]))
    for i in range(len(w_in)):
        np.testing.assert_allclose(
            forward(w_in[i], w_out[i], _inputs(np.random.default_rng(8), clear)),
            forward(start.w_in, start.w_out, _inputs(np.random.default_rng(8), 10.0)),
            atol=1e-12,
        )
    # The search starts from the start's sensor weights times 10 cm / the range.
    np.testing.assert_allclose(w_in[0][:, 3:], start.w_in[:, 3:] * 10.0 / clear, atol=1e-12)
    np.testing.assert_array_equal(w_in[0][:, :3], start.w_in[:, :3])


def test_a_network_grows_into_a_layout_that_sees_more(robot, tmp_path):
    """``arm_camera`` after a ``paper_camera`` network: the six hand sensors keep their
    weights as the first six of fourteen, the forearm's eight start at 0 (so the start
    network is the old one), free space is left alone by every candidate, and what a forearm
    sensor sees reaches the network."""
    small, big = get_layout("paper_camera"), get_layout("arm_camera")
    start = _network(9, "paper_camera")
    cfg = _config(sensors="paper_camera", reflex_sensors="arm_camera", mode="full_arm")
    run = EvolutionRun(cfg, tmp_path, robot=robot, progress=False)
    reflex = Reflex(cfg, run.runner, start, run.fitness, tmp_path)
    assert reflex.runner.rules.sensors == big
    assert reflex.start_point().size == 16 * 14
    rng = np.random.default_rng(9)
    points = np.concatenate(
        [reflex.start_point()[None], reflex.start_point() + rng.normal(size=(4, 16 * 14))]
    )
    w_in, w_out = reflex._matrices(points)
    np.testing.assert_array_equal(w_in[0][:, :9], start.w_in)
    np.testing.assert_array_equal(w_in[0][:, 9:], 0.0)
    offsets = rng.uniform(-10.0, 10.0, size=(50, 3))
    old = np.concatenate([offsets, np.full((50, small.n_sensors), 10.0)], axis=1)
    free = np.concatenate([offsets, np.full((50, big.n_sensors), 10.0)], axis=1)
    seen = free.copy()
    seen[:, 12] = 4.0  # a forearm ray 4 cm from a box
    for i in range(len(points)):
        np.testing.assert_allclose(
            forward(w_in[i], w_out[i], free), forward(start.w_in, start.w_out, old), atol=1e-12
        )
        same = np.allclose(forward(w_in[i], w_out[i], seen), forward(start.w_in, start.w_out, old))
        assert same == (i == 0)
    kept = reflex.network(points[1], {**start.metadata, "sensors": big.to_dict()})
    assert kept.layout == big
    assert kept.w_in.shape == (16, big.n_inputs)


def test_reflex_trials_put_the_box_in_the_way(robot, tmp_path):
    from oscar_kit.evolution.trials import box_in_the_way

    cfg = _config(reflex_blocked=0.5)
    run = EvolutionRun(cfg, tmp_path, robot=robot, progress=False)
    reflex = Reflex(cfg, run.runner, _network(3), run.fitness, tmp_path)
    trials = reflex.trials(0)
    assert len(trials) == cfg.polish_trials
    way = [
        box_in_the_way(robot, reflex.runner.task(int(k), 5.0), q, t)
        for k, q, t in zip(trials.placement, trials.start_q, trials.target, strict=True)
    ]
    assert all(way[5:]) and sum(way[:5]) < 5  # the natural draws first, then the blocked
    np.testing.assert_array_equal(trials.start_q, reflex.trials(0).start_q)  # seeded
    assert not np.array_equal(trials.start_q, reflex.trials(1).start_q)


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_reflex_trials_where_the_start_network_collides(robot, tmp_path, mode):
    """``reflex_blocked_rule="start_collides"``: the blocked trials are those the start
    network collides on (in the run's mode), the natural draws are the same as under the
    hand-path rule, and the draw is seeded."""
    from oscar_kit.bench.workloads import moving_networks
    from oscar_kit.task import OUTCOMES

    w_in, w_out = moving_networks(np.random.default_rng(1), 1)
    start = ControllerNetwork.from_matrices(w_in[0], w_out[0], "primary", {})
    cfg = _config(mode=mode, reflex_blocked=0.5, reflex_blocked_rule="start_collides")
    run = EvolutionRun(cfg, tmp_path / "a", robot=robot, progress=False)
    reflex = Reflex(cfg, run.runner, start, run.fitness, tmp_path / "a")
    trials = reflex.trials(0)
    w_in, w_out = reflex._matrices(reflex.start_point()[None])
    ends = reflex.runner.run_matrices(w_in[0], w_out[0], trials, "primary").outcome
    assert np.all(ends[5:] == OUTCOMES.index("collision"))
    path_cfg = _config(mode=mode, reflex_blocked=0.5)
    path_run = EvolutionRun(path_cfg, tmp_path / "b", robot=robot, progress=False)
    path = Reflex(path_cfg, path_run.runner, start, path_run.fitness, tmp_path / "b").trials(0)
    np.testing.assert_array_equal(trials.start_q[:5], path.start_q[:5])
    np.testing.assert_array_equal(trials.start_q, reflex.trials(0).start_q)
    with pytest.raises(OscarError, match="blocked-trial rule"):
        _config(reflex_blocked_rule="sometimes")


def test_the_batched_box_test_makes_the_single_ones_decisions(robot, tmp_path):
    from oscar_kit.evolution.trials import box_in_the_way, boxes_in_the_way, sample_trials
    from oscar_kit.targets import paper_targets

    run = EvolutionRun(_config(), tmp_path, robot=robot, progress=False)
    rngs = [np.random.default_rng([5, j]) for j in range(400)]
    trials = sample_trials(robot, paper_targets().train, rngs, run.runner)
    single = [
        box_in_the_way(robot, run.runner.task(int(k), 5.0), q, t)
        for k, q, t in zip(trials.placement, trials.start_q, trials.target, strict=True)
    ]
    batched = boxes_in_the_way(run.runner, trials)
    np.testing.assert_array_equal(batched, single)
    assert 0 < batched.sum() < len(batched)


def test_reflex_resumes_bit_for_bit_and_turns_the_sensors(robot, tmp_path):
    whole = EvolutionRun(_config(), tmp_path / "whole", robot=robot, progress=False).run()
    killed = EvolutionRun(_config(), tmp_path / "killed", robot=robot, progress=False)
    # 2 SANE generations, the 4 of the polish, then 5 of the reflex's 8 (checkpointed at 4).
    assert killed.run(stop_after=11).final_report is None
    assert not (tmp_path / "killed" / "best.npz").exists()
    with (tmp_path / "killed" / "reflex_checkpoint.pkl").open("rb") as fh:
        assert pickle.load(fh)["generation"] == 4
    again = EvolutionRun(_config(), tmp_path / "killed", robot=robot, progress=False)
    resumed = again.run(resume=True)
    np.testing.assert_array_equal(resumed.best.weights, whole.best.weights)
    assert resumed.best.metadata["reflex"] == whole.best.metadata["reflex"]
    best = whole.best
    assert best.layout.name == "paper_camera" and best.rules.sensors.name == "paper_camera"
    polished = ControllerNetwork.load(tmp_path / "whole" / "polished.npz")
    assert polished.layout.name == "paper" and "polish" in polished.metadata
    # Only the sensor weights moved; the kept network is never worse than the start.
    np.testing.assert_allclose(best.w_in[:, :3], polished.w_in[:, :3], atol=1e-12)
    np.testing.assert_allclose(best.w_out, polished.w_out, atol=1e-12)
    meta = best.metadata["reflex"]
    assert meta["reflex_generations"] == 8 and meta["reflex_sensors"] == "paper_camera"
    run = EvolutionRun(_config(), tmp_path / "other", robot=robot, progress=False)
    reflex = Reflex(_config(), run.runner, polished, run.fitness, tmp_path / "other")
    kept = reflex.select_score(best.w_in[:, 3:].ravel())
    assert not reflex.select_score(reflex.start_point()).better_than(kept)
    assert kept.pct_within == pytest.approx(meta["selection"]["best_select_pct_within"])


def test_a_reflex_continues_into_a_longer_one_from_its_own_start_only(robot, tmp_path):
    run = EvolutionRun(_config(), tmp_path / "run", robot=robot, progress=False)

    def reflex(generations: int, folder: str, seed: int = 3) -> Reflex:
        cfg = _config(reflex_generations=generations)
        (tmp_path / folder).mkdir(exist_ok=True)
        return Reflex(cfg, run.runner, _network(seed), run.fitness, tmp_path / folder)

    assert reflex(4, "short").run()[3]
    longer = reflex(8, "short").run()
    fresh = reflex(8, "fresh").run()
    np.testing.assert_array_equal(longer[0], fresh[0])
    assert longer[1][-1] == {**fresh[1][-1], "wall_time_s": longer[1][-1]["wall_time_s"]}
    with pytest.raises(InvalidArgument, match="started from another network"):
        reflex(12, "short", seed=4).run()


def test_the_reflex_keeps_its_last_mean_from_the_same_search(robot, tmp_path):
    """``reflex_keep="last"`` keeps the last generation's CMA-ES mean of the same search. A
    finished reflex's checkpoint serves both rules: a run switched to ``"last"`` resumes
    without searching again and ends with the network a run from scratch keeps."""
    best_cfg, last_cfg = _config(), _config(reflex_keep="last")
    kept = EvolutionRun(best_cfg, tmp_path / "a", robot=robot, progress=False).run().best
    path = tmp_path / "a" / "reflex_checkpoint.pkl"
    state = pickle.loads(path.read_bytes())
    assert last_cfg.extends_reflex(best_cfg.to_dict())
    assert not last_cfg.same_reflex(best_cfg.to_dict())  # so a sweep makes its report again
    switched = EvolutionRun(last_cfg, tmp_path / "a", robot=robot, progress=False)
    last = switched.run(resume=True).best
    again = pickle.loads(path.read_bytes())
    assert again["generation"] == state["generation"] == 8
    assert again["history"] == state["history"]  # no generation was searched again
    fresh = EvolutionRun(last_cfg, tmp_path / "b", robot=robot, progress=False).run().best
    np.testing.assert_array_equal(last.weights, fresh.weights)
    np.testing.assert_array_equal(last.labels, fresh.labels)
    polished = ControllerNetwork.load(tmp_path / "a" / "polished.npz")
    reflex = Reflex(last_cfg, switched.runner, polished, switched.fitness, tmp_path / "a")
    mean = reflex.network(np.asarray(state["es"].mean), {})
    np.testing.assert_array_equal(last.weights, mean.weights)
    meta, before = last.metadata["reflex"], kept.metadata["reflex"]
    assert meta["reflex_keep"] == "last" and meta["kept_generation"] == 8
    assert before["reflex_keep"] == "best"
    assert before["kept_generation"] == state["best_generation"] == 4  # not the last
    assert not np.array_equal(kept.weights, last.weights)
    assert meta["selection"]["select_pct_within"] == state["history"][-1]["select_pct_within"]
    switched.close()


def test_final_protocol_replays_the_turned_sensors(robot, tmp_path):
    import oscar_kit as ok

    cfg = _config(final_protocol=True, reflex_generations=2, polish_select_every=2)
    result = EvolutionRun(cfg, tmp_path, robot=robot, progress=False).run()
    report = ok.evaluate(result.best, mode="hand", seed=0, robot=robot)
    assert result.final_report is not None
    assert result.final_report.pct_within_10cm == pytest.approx(report.pct_within_10cm)
    assert result.final_report.pct_collision == pytest.approx(report.pct_collision)


def test_a_reflex_trained_under_noise_reads_it_and_records_the_clean_layout(robot, tmp_path):
    """``reflex_noise_cm`` and ``reflex_dropout`` give the reflex's trials (training and
    selection) noisy readings, seeded by the run; the network it keeps records the layout
    without them, so it is replayed noise-free unless noise is asked for."""
    clean = _config(reflex_generations=2, polish_select_every=2)
    noisy = _config(
        reflex_generations=2, polish_select_every=2, reflex_noise_cm=2.0, reflex_dropout=0.2
    )
    run = EvolutionRun(clean, tmp_path / "run", robot=robot, progress=False)
    start = _network(6)
    quiet = Reflex(clean, run.runner, start, run.fitness, tmp_path / "a")
    loud = Reflex(noisy, run.runner, start, run.fitness, tmp_path / "b")
    read = loud.runner.rules.sensors
    assert (read.noise_cm, read.dropout, read.seed) == (2.0, 0.2, clean.seed)
    assert read.without_noise() == quiet.runner.rules.sensors == get_layout("paper_camera")
    assert loud.start.layout == quiet.start.layout == get_layout("paper_camera")
    # The same candidates on the same trials score otherwise under the noise.
    points = loud.start_point() + np.random.default_rng(0).normal(size=(4, 16 * 6))
    np.testing.assert_array_equal(quiet.trials(1).start_q, loud.trials(1).start_q)
    assert not np.array_equal(quiet._evaluate(points, 1), loud._evaluate(points, 1))
    noisy_best = EvolutionRun(noisy, tmp_path / "noisy", robot=robot, progress=False).run().best
    assert noisy_best.rules.sensors == get_layout("paper_camera")
    assert noisy_best.metadata["reflex"]["reflex_noise_cm"] == 2.0
    for changes, message in (
        ({"reflex_noise_cm": -1.0}, "reflex_noise_cm must be a finite number >= 0"),
        ({"reflex_dropout": 1.0}, r"reflex_dropout must be a probability in \[0, 1\)"),
    ):
        with pytest.raises(InvalidArgument, match=message):
            _config(**changes)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"sensors": "arm", "reflex_sensors": "paper_camera"}, "at least its sensors"),
        ({"reflex_sensors": "camera_proximity"}, "must have the network's reading"),
        ({"reflex_sensors": "camera_direction"}, "bias input and offset cap"),
        ({"reflex_sensors": "nope"}, "valid sensor layouts are: 'paper'"),
        ({"reflex_blocked": 1.5}, r"reflex_blocked must be a share in \[0, 1\]"),
        ({"reflex_penalty": -1.0}, "reflex_penalty must be a finite number >= 0"),
        ({"reflex_sigma": 0.0}, "reflex_sigma must be a finite number > 0"),
        ({"reflex_generations": -1}, "reflex_generations must be an integer >= 0"),
        ({"reflex_keep": "first"}, "reflex keep rule"),
    ],
)
def test_bad_reflex_settings_are_refused(robot, tmp_path, changes, message):
    with pytest.raises(OscarError, match=message):
        _config(**changes)  # refused before any generation runs
    if "reflex_sensors" in changes and changes["reflex_sensors"] != "nope":
        # ... and by the stage, for a start network read under other sensors.
        cfg = _config()
        run = EvolutionRun(cfg, tmp_path, robot=robot, progress=False)
        start = _network(4, changes.get("sensors", "paper_proximity"))  # type: ignore[arg-type]
        with pytest.raises(InvalidArgument, match=message):
            Reflex(cfg, run.runner, start, run.fitness, tmp_path)


def test_secondary_refuses_reflex_and_a_primary_of_other_sensors(robot, tmp_path):
    path = tmp_path / "primary.npz"
    _network(6, "paper_camera").save(path)
    with pytest.raises(InvalidArgument, match="reflex teaches primary networks"):
        _config(stage="secondary", primary_path=str(path))
    cfg = _config(stage="secondary", primary_path=str(path), reflex_generations=0)
    with pytest.raises(InvalidArgument, match="evolve the secondary with sensors='paper_camera'"):
        EvolutionRun(cfg, tmp_path / "run", robot=robot, progress=False)
    ok = _config(
        stage="secondary", primary_path=str(path), reflex_generations=0, sensors="paper_camera"
    )
    EvolutionRun(ok, tmp_path / "run", robot=robot, progress=False).close()


def test_layouts_that_extend_another() -> None:
    """The arm layout reads the hand-frame six first, then its rings; no other pair qualifies
    (another frame, range, reading, or the same layout)."""
    arm, camera = get_layout("arm_camera"), get_layout("paper_camera")
    assert arm.extends(camera) and arm.replace(noise_cm=1.0).extends(camera)
    assert not camera.extends(arm) and not camera.extends(camera)
    assert not arm.extends(get_layout("paper"))  # the world-axis six are other sensors
    assert not arm.replace(range_m=0.2).extends(camera)
    assert not arm.extends(get_layout("paper_proximity"))


def test_widened_labels_are_the_same_network() -> None:
    """Relabelled for a layout that extends its own, a network's weight matrices are its own
    with zero columns for the added sensors (what growing its inputs gives), and it computes
    on the wider observation what it computed on its own inputs."""
    from oscar_kit.evolution.reflex import grown_inputs
    from oscar_kit.network import decode_neurons, widen_labels

    camera, arm = get_layout("paper_camera"), get_layout("arm_camera")
    rng = np.random.default_rng(3)
    labels = rng.integers(0, camera.n_inputs + 7, size=(4, 16, 12))
    weights = rng.normal(size=labels.shape)
    w_in, w_out = decode_neurons(labels, weights, camera.n_inputs)
    wide_in, wide_out = decode_neurons(widen_labels(labels, camera, arm), weights, arm.n_inputs)
    np.testing.assert_array_equal(wide_out, w_out)
    np.testing.assert_array_equal(wide_in[..., 9:], 0.0)
    for i in range(len(labels)):
        np.testing.assert_array_equal(wide_in[i], grown_inputs(w_in[i], camera, arm))
    x = rng.uniform(0.0, 10.0, size=(20, arm.n_inputs))
    np.testing.assert_allclose(
        forward(wide_in[0], wide_out[0], x), forward(w_in[0], w_out[0], x[:, :9]), atol=1e-12
    )
    with pytest.raises(InvalidArgument, match="does not extend 'paper_camera'"):
        widen_labels(labels, camera, get_layout("paper"))


def test_a_secondary_reads_its_own_sensors_of_a_wider_primary(robot, tmp_path) -> None:
    """Behind a primary reading the arm layout, a secondary stage on the hand-frame six runs
    its trials under the primary's layout and saves networks of that layout whose rings are
    unconnected; it resumes to the same result."""
    path = tmp_path / "primary.npz"
    _network(8, "arm_camera").save(path)
    changes = {"stage": "secondary", "primary_path": str(path), "reflex_generations": 0}
    settings = {"sensors": "paper_camera", "polish_generations": 0, **changes}
    cfg = _config(generations=3, **settings)
    run = EvolutionRun(cfg, tmp_path / "run", robot=robot, progress=False)
    assert run.runner.rules.sensors.name == "arm_camera" and cfg.params.n_units == 16
    best = run.run().best
    assert (best.layout.name, best.n_inputs) == ("arm_camera", 17)
    assert best.metadata["evolved_sensors"]["name"] == "paper_camera"
    np.testing.assert_array_equal(best.w_in[:, 9:], 0.0)
    assert np.abs(best.w_in[:, :9]).sum() > 0.0
    first = EvolutionRun(_config(generations=2, **settings), tmp_path / "resumed", progress=False)
    first.run()
    resumed = EvolutionRun(cfg, tmp_path / "resumed", robot=robot, progress=False).run(resume=True)
    np.testing.assert_array_equal(resumed.best.labels, best.labels)
    np.testing.assert_array_equal(resumed.best.weights, best.weights)
    # A polish over every input would connect the rings: refused.
    with pytest.raises(InvalidArgument, match="use polish_dense=false"):
        EvolutionRun(_config(polish_dense=True, **settings), tmp_path / "dense", progress=False)
    # The world-axis six are not the first of the arm layout: refused as before.
    with pytest.raises(InvalidArgument, match="evolve the secondary with sensors='arm_camera'"):
        EvolutionRun(_config(sensors="paper", **changes), tmp_path / "paper", progress=False)


@pytest.mark.parametrize(
    ("mode", "primary_sensors", "reads"),
    [("hand", "camera_20cm", "paper_camera"), ("full_arm", "arm_camera_20cm", "arm_camera")],
)
def test_a_secondary_reads_its_primarys_sensors_nearer(
    robot, tmp_path, mode, primary_sensors, reads
) -> None:
    """Behind a 20 cm primary, a secondary stage on the 10 cm hand-frame six runs the primary
    at its own 20 cm and the secondaries at 10 cm (the primary's layout there; in full-arm
    mode with the rings unconnected), as the one-layout pairs and the two-stage controller
    do; the saved secondary records that view."""
    from oscar_kit.controller import TwoStageController
    from oscar_kit.evolution.trials import test_trials
    from oscar_kit.reach.rules import same_sensors
    from oscar_kit.rollout.evaluate import evaluate_networks
    from oscar_kit.rollout.secondary import run_secondary

    path = tmp_path / "primary.npz"
    primary = _network(8, primary_sensors)
    primary.save(path)
    changes = {"stage": "secondary", "primary_path": str(path), "reflex_generations": 0}
    cfg = _config(generations=2, mode=mode, sensors="paper_camera", polish_generations=0, **changes)
    run = EvolutionRun(cfg, tmp_path / "run", robot=robot, progress=False)
    assert run.runner.rules.sensors.range_m == 0.2
    assert same_sensors(run.runner.rules.sensors, get_layout(primary_sensors))
    view = run.runner.secondary_sensors
    assert view.range_m == 0.1 and same_sensors(view, get_layout(reads))
    best = run.run().best
    assert same_sensors(best.layout, get_layout(reads)) and best.layout.shortens(primary.layout)
    # The runner's secondary trials are the primary at 20 cm, then the secondary at 10 cm.
    trials = test_trials(robot, 5, run.runner)
    got = run.runner.run([best] * len(trials), trials)
    from oscar_kit.rollout import TrialBatch

    batch = TrialBatch(trials.placement, trials.start_q, trials.target)
    base = cfg.rules
    want = run_secondary(
        run.backend,
        primary,
        best.w_in,
        best.w_out,
        batch,
        base.replace(step_limit_deg=1.0, sensors=get_layout(reads)),
        primary_rules=base.replace(step_limit_deg=5.0, sensors=get_layout(primary_sensors)),
    ).secondary
    np.testing.assert_array_equal(got.final_distance_cm, want.final_distance_cm)
    # The pair runs as one controller, and the run's report is the protocol's for it.
    TwoStageController(primary, best)
    report = evaluate_networks(primary, best, robot=robot, mode=mode, joint_limits="saturate")
    assert (
        report.to_dict()["per_placement"] == run.final_evaluation(best).to_dict()["per_placement"]
    )
    run.close()


def test_two_stages_of_other_sensors_are_refused(robot) -> None:
    """A primary whose reflex turned its sensors runs with a secondary of the same sensors
    only: both the controller and the batched protocol say so (a network is never read under
    sensors it was not evolved with, nor under another reading)."""
    import oscar_kit as ok
    from oscar_kit.controller import TwoStageController
    from oscar_kit.rollout.evaluate import evaluate_networks

    turned = _network(7, "paper_camera")
    secondary = ControllerNetwork(
        turned.labels, turned.weights, "secondary", {"sensors": get_layout("paper").to_dict()}
    )
    with pytest.raises(InvalidArgument, match="a two-stage controller reads one layout"):
        TwoStageController(turned, secondary)
    with pytest.raises(InvalidArgument, match="reads sensor layout 'paper'"):
        evaluate_networks(turned, secondary, robot=robot, targets=np.array([[0.3, 0.2, 0.3]]))
    proximity = _network(7, "paper_proximity")
    with pytest.raises(InvalidArgument, match="reads sensor layout 'paper_proximity'"):
        ok.evaluate(proximity, rules=ok.ReachRules(), robot=robot)
    same = ControllerNetwork(
        turned.labels, turned.weights, "secondary", {"sensors": turned.layout.to_dict()}
    )
    both = TwoStageController(turned, same)  # one layout: fine, and replayed under it
    assert both.rules is not None and both.rules.sensors.name == "paper_camera"


def test_joint_inputs_are_held_like_the_offsets(robot, tmp_path):
    """Under a layout with joint angles the reflex adapts the sensor columns only: the offset
    and joint-angle weights stay the start's, free space is left alone, and the trials read
    the reflex's layout; a reflex layout without the joints is refused."""
    start = _network(7, "paper_joints")
    cfg = _config(sensors="paper_joints", reflex_sensors="camera_joints")
    run = EvolutionRun(cfg, tmp_path, robot=robot, progress=False)
    reflex = Reflex(cfg, run.runner, start, run.fitness, tmp_path)
    rng = np.random.default_rng(3)
    points = reflex.start_point() + rng.normal(size=(4, reflex.start_point().size))
    assert reflex.start_point().size == 16 * 6
    w_in, _ = reflex._matrices(points)
    np.testing.assert_array_equal(w_in[:, :, :3], np.broadcast_to(start.w_in[:, :3], (4, 16, 3)))
    np.testing.assert_array_equal(w_in[:, :, 9:], np.broadcast_to(start.w_in[:, 9:], (4, 16, 3)))
    assert not np.allclose(w_in[:, :, 3:9], start.w_in[:, 3:9])
    free = np.concatenate([_inputs(rng, 10.0), rng.uniform(-2.0, 2.0, size=(50, 3))], axis=1)
    for i in range(len(points)):
        np.testing.assert_allclose(
            forward(w_in[i], start.w_out, free), forward(start.w_in, start.w_out, free), atol=1e-12
        )
    assert reflex.runner.rules.sensors.name == "camera_joints"
    with pytest.raises(InvalidArgument, match="joint angles"):
        Reflex(_config(sensors="paper_joints"), run.runner, start, run.fitness, tmp_path)


def test_a_bias_input_is_searched_with_the_sensors(robot, tmp_path):
    """Under a layout with a constant input the reflex adapts the sensor and constant
    columns, holding each unit's input when every sensor is clear: free space is left alone,
    while the sensor weights' sums may change (they cannot without the constant)."""
    start = _network(9, "paper_bias")
    cfg = _config(sensors="paper_bias", reflex_sensors="camera_bias")
    run = EvolutionRun(cfg, tmp_path, robot=robot, progress=False)
    reflex = Reflex(cfg, run.runner, start, run.fitness, tmp_path)
    rng = np.random.default_rng(3)
    assert reflex.start_point().size == 16 * 7
    points = reflex.start_point() + rng.normal(size=(4, reflex.start_point().size))
    w_in, _ = reflex._matrices(points)
    np.testing.assert_array_equal(w_in[:, :, :3], np.broadcast_to(start.w_in[:, :3], (4, 16, 3)))
    assert not np.allclose(w_in[:, :, 9], start.w_in[:, 9])
    assert not np.allclose(w_in[:, :, 3:9].sum(axis=2), start.w_in[:, 3:9].sum(axis=1))
    free = np.concatenate([_inputs(rng, 10.0), np.full((50, 1), 10.0)], axis=1)
    for i in range(len(points)):
        np.testing.assert_allclose(
            forward(w_in[i], start.w_out, free), forward(start.w_in, start.w_out, free), atol=1e-12
        )
    assert reflex.runner.rules.sensors.name == "camera_bias"
    with pytest.raises(InvalidArgument, match="bias input"):
        Reflex(
            _config(sensors="paper_bias", reflex_sensors="paper_camera"),
            run.runner,
            start,
            run.fitness,
            tmp_path,
        )


def test_the_reflex_keeps_the_networks_offset_cap(robot, tmp_path):
    """A network evolved with another offset cap is taught under the reflex layout of that
    cap; a layout of the paper's cap is a clear error that names both."""
    start = _network(9, "paper_cap30")
    cfg = _config(sensors="paper_cap30", reflex_sensors="camera_cap30")
    run = EvolutionRun(cfg, tmp_path, robot=robot, progress=False)
    reflex = Reflex(cfg, run.runner, start, run.fitness, tmp_path)
    assert reflex.runner.rules.sensors.offset_cap_cm == 30.0
    with pytest.raises(InvalidArgument, match="at 10 cm.*at 30 cm"):  # when configured
        _config(sensors="paper_cap30", reflex_sensors="paper_camera")


def test_the_reflex_has_its_own_population_size(robot, tmp_path):
    """``reflex_popsize`` sizes the reflex's CMA-ES alone; ``None`` is the polish's size, as
    every run made before the knob existed (whose saved settings lack it) ran."""
    from oscar_kit.evolution.polish import CHECKPOINT as POLISH_CHECKPOINT
    from oscar_kit.sweep import polish_trials_used

    cfg = _config(reflex_popsize=4)
    run = EvolutionRun(cfg, tmp_path / "own", robot=robot, progress=False)
    assert run.run(stop_after=10).final_report is None  # 2 SANE, 4 polish, 4 reflex
    with (tmp_path / "own" / POLISH_CHECKPOINT).open("rb") as fh:
        assert pickle.load(fh)["es"].popsize == 6
    with (tmp_path / "own" / "reflex_checkpoint.pkl").open("rb") as fh:
        assert pickle.load(fh)["es"].popsize == 4
    assert cfg.reflex_candidates == 4 and _config().reflex_candidates == 6
    # Trials: the polish's 4 generations of 6 candidates, the reflex's 8 of 4, on 10 trials
    # each, plus the selection points (the start and every 4 generations: 2 + 3) on 40.
    assert polish_trials_used(cfg) == 4 * 6 * 10 + 8 * 4 * 10 + (2 + 3) * 40
    saved = _config().to_dict()
    del saved["reflex_popsize"]
    assert _config().same_reflex(saved) and not cfg.same_reflex(saved)
    with pytest.raises(OscarError, match="reflex_popsize must be an integer >= 2"):
        _config(reflex_popsize=1)


def test_the_reflex_has_its_own_trial_count(robot, tmp_path):
    """``reflex_trials`` sizes the reflex's training trials alone (its blocked share too);
    ``None`` is the polish's count, as every run made before the knob existed ran."""
    from oscar_kit.evolution.trials import boxes_in_the_way
    from oscar_kit.sweep import polish_trials_used

    cfg = _config(reflex_trials=4)
    run = EvolutionRun(cfg, tmp_path / "a", robot=robot, progress=False)
    trials = Reflex(cfg, run.runner, _network(3), run.fitness, tmp_path / "a").trials(0)
    default = Reflex(_config(), run.runner, _network(3), run.fitness, tmp_path / "b").trials(0)
    assert len(trials) == 4 and len(default) == 10
    assert boxes_in_the_way(run.runner, trials)[2:].all()  # reflex_blocked=0.5 of the four
    np.testing.assert_array_equal(trials.start_q[:2], default.start_q[:2])  # the same draws
    assert cfg.reflex_trial_count == 4 and _config().reflex_trial_count == 10
    # The polish's 4 generations of 6 candidates on 10 trials, the reflex's 8 on 4, plus the
    # selection points (the start and every 4 generations: 2 + 3) on 40.
    assert polish_trials_used(cfg) == 4 * 6 * 10 + 8 * 6 * 4 + (2 + 3) * 40
    saved = _config().to_dict()
    del saved["reflex_trials"]
    assert _config().same_reflex(saved) and not cfg.same_reflex(saved)
    with pytest.raises(OscarError, match="reflex_trials must be a positive integer, got 0"):
        _config(reflex_trials=0)
