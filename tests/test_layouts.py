"""Sensor layouts: the sensor model against independent geometry, networks of any input width
under their recorded layout, and seeded noise."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import oscar_kit as ok
from oscar_kit.bench.workloads import random_networks
from oscar_kit.evolution import EvolutionConfig, EvolutionRun
from oscar_kit.reach.rules import ReachRules
from oscar_kit.rollout import BatchedBackend, TrialBatch
from oscar_kit.sane import SANEParams
from oscar_kit.scene import Scene
from oscar_kit.world import World
from oscar_kit.world.layout import (
    ARM_LAYOUT,
    LAYOUTS,
    PAPER_LAYOUT,
    SensorLayout,
    SensorSite,
    get_layout,
)

from .corpus import equal_to_rounding


def _configs(rng, n):
    q = np.zeros((n, 6))
    q[:, 0] = rng.uniform(-1.5, 1.5, n)
    q[:, 1] = rng.uniform(-1.9, 1.9, n)
    q[:, 2] = rng.uniform(-2.6, 2.6, n)
    return q


def _read(world, layout, q, scene):
    poses = world.contacts("full_arm").body_poses(q)
    sensors = world.layout_sensors(layout)
    origins, dirs = sensors.rays(poses.rotation, poses.translation, poses.half_axis)
    read = sensors.read_cm(poses.rotation, poses.translation, poses.half_axis, scene)
    return origins, dirs, read


def test_the_paper_layout_is_the_hand_sensors_bit_for_bit(robot, rng) -> None:
    scenes = ok.paper_scenes()
    world = World(robot, scenes)
    q = _configs(rng, 600)
    scene = rng.integers(0, 12, 600)
    renamed = PAPER_LAYOUT.replace(name="copy")  # the general path, not the paper's own
    _, _, general = _read(world, renamed, q, scene)
    hand = world.contacts("full_arm").body_poses(q).translation[:, -1]
    np.testing.assert_array_equal(general, world.sensors.read_cm(hand, scene))
    assert (general < 10.0).sum() > 20


def test_arm_rays_against_trimesh_ray_casting_and_the_floor_plane(robot, rng) -> None:
    """Every ray of the arm layout, in every paper scene, against trimesh's ray casting on the
    box's triangles and the analytic floor plane."""
    scenes = ok.paper_scenes()
    world = World(robot, scenes)
    q = _configs(rng, 400)
    scene = rng.integers(0, 12, 400)
    origins, dirs, read = _read(world, ARM_LAYOUT, q, scene)
    assert read.shape == (400, ARM_LAYOUT.n_sensors)
    near = 0
    for i in range(400):
        box = scenes[int(scene[i])].obstacles[0].mesh
        o, d = origins[i], dirs[i]
        want = np.full(len(o), np.inf)
        loc, ray, _ = box.ray.intersects_location(o, d, multiple_hits=True)
        for p, r in zip(loc, ray, strict=True):
            t = float(np.dot(p - o[r], d[r]))
            if t >= 0:
                want[r] = min(want[r], t)
        want[box.contains(o)] = 0.0
        down = d[:, 2] < 0
        floor = np.where(
            o[:, 2] <= 0, 0.0, np.where(down, o[:, 2] / -np.where(down, d[:, 2], -1), np.inf)
        )
        want = np.minimum(np.minimum(want, floor) * 100.0, 10.0)
        np.testing.assert_allclose(read[i], want, atol=1e-7)
        near += int((want < 10.0).sum())
    assert near > 100  # the rays do see things


def test_rays_start_on_the_link_surface_and_turn_with_it(robot, rng) -> None:
    world = World(robot, [ok.paper_scene(0)])
    q = _configs(rng, 50)
    origins, dirs, _ = _read(world, ARM_LAYOUT, q, np.zeros(50, np.int64))
    poses = world.contacts("full_arm").body_poses(q)
    forearm = world.contacts("full_arm").body_names.index("link3")
    axis = poses.half_axis[:, forearm]
    axis = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    ring = slice(6, 10)  # the forearm ring, across the link
    np.testing.assert_allclose(np.einsum("nsi,ni->ns", dirs[:, ring], axis), 0.0, atol=1e-12)
    gap = origins[:, ring] - poses.translation[:, forearm][:, None]
    np.testing.assert_allclose(np.linalg.norm(gap, axis=2), 0.05, atol=1e-12)  # forearm radius


def test_a_sphere_obstacle_against_the_closed_form(robot) -> None:
    """Ray casting on a mesh obstacle (a fine icosphere) against the analytic ray-sphere hit."""
    center, radius = np.array([0.55, 0.1, 0.8]), 0.12
    ball = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    ball.apply_translation(center)
    world = World(robot, [Scene([ball], floor=False)])
    rng = np.random.default_rng(7)
    q = _configs(rng, 3000)
    origins, dirs, read = _read(world, ARM_LAYOUT, q, np.zeros(3000, np.int64))
    oc = origins - center
    b = np.einsum("nsi,nsi->ns", oc, dirs)
    c = np.einsum("nsi,nsi->ns", oc, oc) - radius**2
    disc = b * b - c
    t = np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    t = np.where(c <= 0, 0.0, np.where(t >= 0, t, np.inf))
    want = np.minimum(t * 100.0, 10.0)
    seen = want < 10.0
    assert seen.sum() > 30
    np.testing.assert_allclose(read[seen], want[seen], atol=0.05)  # the mesh's facets: < 0.5 mm


def test_layouts_as_data() -> None:
    assert get_layout(None) is PAPER_LAYOUT and get_layout("arm") is ARM_LAYOUT
    assert ARM_LAYOUT.n_inputs == 17 and PAPER_LAYOUT.n_inputs == 9
    assert PAPER_LAYOUT.sensor_names == ("behind", "front", "left", "right", "above", "below")
    for layout in (*LAYOUTS.values(), ARM_LAYOUT.replace(noise_cm=1.5, dropout=0.1, seed=3)):
        assert SensorLayout.from_dict(layout.to_dict()) == layout
        assert ReachRules.from_dict(ReachRules(sensors=layout).to_dict()).sensors == layout
    with pytest.raises(ok.OscarError, match="sensor layout"):
        get_layout("everywhere")
    with pytest.raises(ok.OscarError, match="unit vectors"):
        SensorSite("x", "link3", 0.0, ((1.0, 1.0, 0.0),))
    with pytest.raises(ok.OscarError, match="along"):
        SensorSite("x", "link3", 1.5)
    with pytest.raises(ok.OscarError, match="dropout"):
        ARM_LAYOUT.replace(dropout=1.0)
    with pytest.raises(ok.OscarError, match="sensor body"):
        World(ok.Oscar6(), [ok.paper_scene(0)]).layout_sensors(
            SensorLayout("bad", (SensorSite("s", "link9"),))
        )


def _arm_network(rng) -> ok.ControllerNetwork:
    labels = rng.integers(0, ARM_LAYOUT.n_inputs + 7, size=(16, 12))
    weights = rng.normal(0, 2, size=(16, 12))
    return ok.ControllerNetwork(labels, weights, "primary", {"sensors": "arm", "mode": "full_arm"})


def test_networks_of_any_width_run_under_their_recorded_layout(robot, rng, tmp_path) -> None:
    net = _arm_network(rng)
    assert net.n_inputs == 17 and net.w_in.shape == (16, 17) and net.rules.sensors == ARM_LAYOUT
    back = ok.ControllerNetwork.load(net.save(tmp_path / "arm.npz"))
    assert back.rules == net.rules and np.array_equal(back.w_in, net.w_in)
    # evaluate replays it under its layout; the batched back-end gives the per-arm results.
    placements = [1, 4]
    report = ok.evaluate(back, placements=placements)
    assert report.mode == "full_arm" and report.n_trials > 50
    with pytest.raises(ok.OscarError, match="sensor layout 'arm'"):
        ok.evaluate(back, placements=placements, sensors="paper")
    with pytest.raises(ok.OscarError, match="last dimension 17"):
        back.outputs(np.zeros(9))
    paper_rules = ReachRules(mode="full_arm")
    trials = TrialBatch(
        np.array([1]), np.array([[0.3, 0.2, 0.4, 0, 0, 0]]), np.array([[0.7, 0, 0.6]])
    )
    with pytest.raises(ok.OscarError, match="do not read this sensor layout"):
        BatchedBackend(robot).run(back.w_in, back.w_out, trials, paper_rules)


def test_serial_and_batched_agree_under_the_arm_layout(robot) -> None:
    from oscar_kit.bench.workloads import protocol_batch
    from oscar_kit.rollout import SerialBackend

    trials = protocol_batch(robot, seed=0).take(np.arange(60))
    rng = np.random.default_rng(3)
    labels = rng.integers(0, 24, size=(60, 16, 12))
    weights = rng.normal(0, 2, size=(60, 16, 12))
    w_in, w_out = ok.network.decode_neurons(labels, weights, 17)
    for mode in ("hand", "full_arm"):
        rules = ReachRules(mode=mode, sensors="arm")
        a = BatchedBackend(robot, fused=False).run(w_in, w_out, trials, rules)
        b = SerialBackend(robot).run(w_in, w_out, trials, rules)
        for f in ("outcome", "moves", "final_q", "score"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
        # The default compiles the networks in full-arm mode (to rounding, no trial apart).
        assert len(equal_to_rounding(BatchedBackend(robot).run(w_in, w_out, trials, rules), b)) == 0


def test_noise_is_seeded_per_trial_and_bounded(robot) -> None:
    from oscar_kit.bench.workloads import protocol_batch

    trials = protocol_batch(robot, seed=0).take(np.arange(80))
    w_in, w_out = random_networks(np.random.default_rng(2), 80, weight_sd=0.5)
    noisy = PAPER_LAYOUT.replace(noise_cm=2.0, dropout=0.1, seed=4)
    rules = ReachRules(sensors=noisy)
    backend = BatchedBackend(robot)
    full = backend.run(w_in, w_out, trials, rules)
    part = backend.run(w_in[40:], w_out[40:], trials.take(np.arange(40, 80)), rules)
    np.testing.assert_array_equal(full.final_q[40:], part.final_q)  # a trial's own noise
    clean = backend.run(w_in, w_out, trials, ReachRules())
    assert not np.array_equal(full.final_q, clean.final_q)
    other = backend.run(w_in, w_out, trials, ReachRules(sensors=noisy.replace(seed=5)))
    assert not np.array_equal(full.final_q, other.final_q)
    # Readings: within [0, range]; dropouts read the range; the same observation twice is equal.
    from oscar_kit.reach.engine import Lockstep

    world = World(robot, ok.paper_scenes())
    t = trials.take(np.arange(10))
    ls = Lockstep(world, rules, t.start_q, t.target, t.placement)
    first, again = ls.inputs().sensors_cm, ls.inputs().sensors_cm
    np.testing.assert_array_equal(first, again)
    assert np.all((first >= 0) & (first <= 10.0))
    quiet = Lockstep(world, ReachRules(), t.start_q, t.target, t.placement)
    assert not np.array_equal(first, quiet.inputs().sensors_cm)
    # A trial reads its own noise wherever it runs: alone, or restarted in another's slot.
    alone = Lockstep(world, rules, t.start_q[7:8], t.target[7:8], t.placement[7:8])
    np.testing.assert_array_equal(alone.inputs().sensors_cm[0], first[7])
    ls = Lockstep(world, rules, t.start_q.copy(), t.target.copy(), t.placement.copy())
    ls.step(np.ones(10, dtype=bool), np.zeros((10, 3)))  # every trial stops
    ls.restart([2], t.start_q[7:8], t.target[7:8], t.placement[7:8])
    np.testing.assert_array_equal(ls.inputs_of([2]).sensors_cm[0], first[7])


def test_trial_noise_is_each_trials_own_and_bounded() -> None:
    """Each trial's noise comes from its own key, whatever the batch; noisy readings stay in
    [0, range] and a missed one reads the range (closed forms of the clip and the dropout)."""
    from oscar_kit.world.layout import TrialNoise

    layout = PAPER_LAYOUT.replace(noise_cm=3.0, dropout=0.25, seed=1)
    keys = [[1, 7, 8], [1, 9, 9], [1, 7, 8]]
    both = TrialNoise.draw(layout, keys, 5)
    one = TrialNoise.draw(layout, keys[1:2], 5)
    np.testing.assert_array_equal(both.noise_cm[1], one.noise_cm[0])
    np.testing.assert_array_equal(both.missed[0], both.missed[2])  # same key, same noise
    assert not np.array_equal(both.noise_cm[0], both.noise_cm[1])
    assert 0.1 < both.missed.mean() < 0.4
    clean = np.array([[0.5, 5.0, 9.5, 10.0, 10.0, 2.0]] * 3)
    rows, moves = np.array([0, 1, 2]), np.array([4, 0, 4])
    read = both.apply(layout, clean, rows, moves)
    noise, missed = both.noise_cm[rows, moves], both.missed[rows, moves]
    want = np.where(missed, 10.0, np.minimum(np.maximum(clean + noise, 0.0), 10.0))
    np.testing.assert_array_equal(read, want)
    assert np.all((read >= 0.0) & (read <= 10.0))
    # Noise on what is seen only: a clear reading stays exactly the range; the rest as before.
    returns = layout.replace(noise_when_clear=False)
    only = TrialNoise.draw(returns, keys, 5)
    np.testing.assert_array_equal(only.noise_cm, both.noise_cm)  # the same draws
    read = only.apply(returns, clean, rows, moves)
    np.testing.assert_array_equal(read, np.where(clean == 10.0, 10.0, want))
    assert only.rows(np.array([1])).when_clear is False
    assert returns.without_noise() == layout.without_noise() == PAPER_LAYOUT
    assert SensorLayout.from_dict(returns.to_dict()) == returns
    assert "noise_when_clear" not in layout.to_dict()
    with pytest.raises(ok.OscarError, match="noise_when_clear must be True or False"):
        layout.replace(noise_when_clear=0)


def test_evolving_with_the_arm_layout(robot, tmp_path) -> None:
    cfg = EvolutionConfig(
        generations=2,
        seed=1,
        mode="full_arm",
        sensors="arm",
        params=SANEParams(n_neurons=80, n_blueprints=20),
        final_protocol=False,
    )
    assert cfg.params.n_units == 24 and cfg.rules.sensors == ARM_LAYOUT
    result = EvolutionRun(cfg, tmp_path / "run", robot=robot, progress=False).run()
    assert result.best.n_inputs == 17 and result.best.rules.sensors == ARM_LAYOUT
    saved = ok.ControllerNetwork.load(tmp_path / "run" / "best.npz")
    assert saved.rules == result.best.rules
    with pytest.raises(ok.OscarError, match="n_units"):
        EvolutionConfig(sensors="arm", params=SANEParams(n_units=20))


def test_the_env_observes_the_layout(robot) -> None:
    from oscar_kit.env import OscarReachEnv

    env = OscarReachEnv(rules=ReachRules(mode="full_arm", sensors="arm"), robot=robot)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.shape == (17,) and obs.shape == (17,)
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize(
    ("distance", "proximity"), [("paper", "paper_proximity"), ("paper_camera", "camera_proximity")]
)
def test_proximity_reads_the_range_minus_the_distance(robot, distance, proximity, tmp_path) -> None:
    from oscar_kit.bench.workloads import protocol_batch
    from oscar_kit.reach.engine import Lockstep

    near, prox = get_layout(distance), get_layout(proximity)
    assert prox.reading == "proximity" and not prox.is_paper
    assert get_layout(prox.to_dict()) == prox  # the rule survives a file
    trials = protocol_batch(robot, seed=0).take(np.arange(120))
    world = World(robot, ok.paper_scenes())
    a = Lockstep(world, ReachRules(sensors=near), trials.start_q, trials.target, trials.placement)
    b = Lockstep(world, ReachRules(sensors=prox), trials.start_q, trials.target, trials.placement)
    rng = np.random.default_rng(5)
    seen_close = 0
    while a.running:
        sa, sb = a.inputs(), b.inputs()
        np.testing.assert_array_equal(sa.trial, sb.trial)
        np.testing.assert_array_equal(sb.sensors_cm, 10.0 - sa.sensors_cm)
        np.testing.assert_array_equal(sb.offset_cm, sa.offset_cm)
        seen_close += int((sa.sensors_cm < 10.0).any(axis=1).sum())
        dq = rng.uniform(-1, 1, size=(len(sa), 3)) * np.radians(5.0)
        stop = np.zeros(len(sa), dtype=bool)
        a.step(stop, dq)
        b.step(stop, dq)
    assert seen_close > 50  # the comparison saw obstacles, not only clear sensors
    # The one-arm observation agrees with the batch, and a network keeps its rule in its file.
    task = ok.ReachTask(robot, ok.paper_scene(0), rules=ReachRules(sensors=prox))
    q = trials.start_q[0]
    obs = task.observe(q, trials.target[0], 0)
    far = ok.ReachTask(robot, ok.paper_scene(0), rules=ReachRules(sensors=near))
    np.testing.assert_array_equal(
        obs.sensors_cm, 10.0 - far.observe(q, trials.target[0], 0).sensors_cm
    )
    labels = rng.integers(0, 16, size=(16, 12))
    net = ok.ControllerNetwork(
        labels, rng.normal(size=(16, 12)), metadata={"sensors": prox.to_dict()}
    )
    back = ok.ControllerNetwork.load(net.save(tmp_path / "p.npz"))
    assert back.layout == prox and back.rules.sensors.reading == "proximity"


def test_an_unknown_reading_is_refused() -> None:
    with pytest.raises(ok.errors.UnknownName, match="reading"):
        PAPER_LAYOUT.replace(reading="inverse")


def _on_every_back_end(robot, w_in, w_out, trials, rules):
    """The serial back-end's results, after checking that the numpy step loop equals them bit
    for bit and the compiled loops to rounding, no trial apart."""
    from oscar_kit.rollout import SerialBackend

    serial = SerialBackend(robot).run(w_in, w_out, trials, rules)
    step = BatchedBackend(robot, fused=False).run(w_in, w_out, trials, rules)
    for f in ("outcome", "moves", "final_q", "score"):
        np.testing.assert_array_equal(getattr(step, f), getattr(serial, f), err_msg=f)
    compiled = BatchedBackend(robot).run(w_in, w_out, trials, rules)
    assert len(equal_to_rounding(compiled, serial)) == 0
    return serial


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_proximity_on_every_back_end(robot, mode) -> None:
    from oscar_kit.bench.workloads import protocol_batch

    trials = protocol_batch(robot, seed=0).take(np.arange(0, 587, 5))
    w_in, w_out = random_networks(np.random.default_rng(8), len(trials), weight_sd=0.5)
    rules = ReachRules(mode=mode, sensors="paper_proximity")
    # The compiled loops apply the reading themselves: to rounding, no trial apart.
    serial = _on_every_back_end(robot, w_in, w_out, trials, rules)
    # The reading matters: the same networks under the distance reading move otherwise.
    other = BatchedBackend(robot).run(w_in, w_out, trials, ReachRules(mode=mode))
    assert not np.array_equal(other.final_q, serial.final_q)


def _extra_inputs_on_every_back_end(robot, mode, layout, extra_weights, extra_inputs) -> None:
    """A layout that adds inputs after the six sensors: the trials see the paper's 9 inputs,
    then ``extra_inputs(trials)``; the step loops agree bit for bit, the compiled ones to
    rounding; networks whose extra weights are 0 move as the paper's 9-input ones, and
    ``extra_weights`` (n, 16, k) change what they do."""
    from oscar_kit.bench.workloads import moving_networks, protocol_batch
    from oscar_kit.reach.engine import Lockstep

    trials = protocol_batch(robot, seed=0).take(np.arange(0, 587, 5))
    rules = ReachRules(mode=mode, sensors=layout)
    world = World(robot, ok.paper_scenes())
    seen = Lockstep(world, rules, trials.start_q, trials.target, trials.placement).inputs()
    np.testing.assert_array_equal(seen.vector[:, 9:], extra_inputs(trials))
    paper = Lockstep(
        world, ReachRules(mode=mode), trials.start_q, trials.target, trials.placement
    ).inputs()
    np.testing.assert_array_equal(seen.vector[:, :9], paper.vector)

    w9, w_out = moving_networks(np.random.default_rng(3), len(trials))
    extra = extra_weights(len(trials))
    serial = _on_every_back_end(robot, np.concatenate([w9, extra], axis=2), w_out, trials, rules)
    blind = np.concatenate([w9, np.zeros_like(extra)], axis=2)
    nine = BatchedBackend(robot).run(w9, w_out, trials, ReachRules(mode=mode))
    assert len(equal_to_rounding(BatchedBackend(robot).run(blind, w_out, trials, rules), nine)) == 0
    assert not np.array_equal(serial.final_q, nine.final_q)
    with pytest.raises(ok.OscarError, match=str(layout.n_inputs)):
        BatchedBackend(robot).run(w9, w_out, trials, rules)


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_joint_inputs_on_every_back_end(robot, mode) -> None:
    """``paper_joints``: the controllers read the controlled joints' angles after the six
    sensors, on every back-end."""
    layout = get_layout("paper_joints")
    assert (layout.n_inputs, layout.n_sensors, layout.sensor_columns) == (12, 6, slice(3, 9))
    assert get_layout(layout.to_dict()) == layout and "joint_inputs" not in PAPER_LAYOUT.to_dict()
    _extra_inputs_on_every_back_end(
        robot,
        mode,
        layout,
        lambda n: np.random.default_rng(4).normal(0.0, 1.0, size=(n, 16, 3)),
        lambda trials: trials.start_q[:, :3],
    )


@pytest.mark.parametrize("layout", ["paper_joints", "paper_bias"])
def test_extra_inputs_in_the_one_arm_api_and_the_env(robot, layout) -> None:
    """The one-arm API and the env read a layout's extra inputs after the paper's 9: the
    controlled joints' angles, or the constant 10."""
    from oscar_kit.env import OscarReachEnv

    rules = ReachRules(sensors=layout)
    n = get_layout(layout).n_inputs
    task = ok.ReachTask(robot, ok.paper_scene(0), rules=rules)
    q = robot.neutral()
    q[:3] = (0.3, -0.4, 0.5)
    obs = task.observe(q, np.array([0.5, 0.1, 0.4]), 0)
    assert obs.vector.shape == (n,)
    np.testing.assert_array_equal(obs.vector[9:], q[:3] if n == 12 else [10.0])
    plain = ok.ReachTask(robot, ok.paper_scene(0)).observe(q, np.array([0.5, 0.1, 0.4]), 0)
    np.testing.assert_array_equal(obs.vector[:9], plain.vector)
    env = OscarReachEnv(rules=rules, robot=robot)
    seen, _ = env.reset(seed=2)
    assert env.observation_space.shape == (n,) and env.observation_space.contains(seen)
    np.testing.assert_allclose(seen[9:], env._q[:3] if n == 12 else [10.0], atol=1e-6)
    with pytest.raises(ok.OscarError, match="bias_input"):
        PAPER_LAYOUT.replace(bias_input=1)


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_a_bias_input_on_every_back_end(robot, mode) -> None:
    """``paper_bias``: the controllers read a constant 10 after the six sensors, on every
    back-end."""
    from oscar_kit.controller import BIAS_INPUT

    layout = get_layout("paper_bias")
    assert (layout.n_inputs, layout.n_sensors, layout.bias_column) == (10, 6, 9)
    assert get_layout(layout.to_dict()) == layout and "bias_input" not in PAPER_LAYOUT.to_dict()
    _extra_inputs_on_every_back_end(
        robot,
        mode,
        layout,
        lambda n: np.random.default_rng(4).normal(0.0, 0.3, size=(n, 16, 1)),
        lambda trials: np.full((len(trials), 1), BIAS_INPUT),
    )

    with pytest.raises(ok.OscarError, match="bias_input"):
        PAPER_LAYOUT.replace(bias_input=1)


def test_the_direction_cap_keeps_the_offsets_direction() -> None:
    from oscar_kit.controller import capped_offsets_cm

    offsets_m = np.array([[1.4, 0.3, -0.6], [0.05, -0.02, 0.08], [0.0, -0.3, 0.1]])
    np.testing.assert_allclose(
        capped_offsets_cm(offsets_m, "direction"),
        [[10.0, 30 / 14, -60 / 14], [5.0, -2.0, 8.0], [0.0, -10.0, 10 / 3]],
        rtol=1e-14,
    )
    np.testing.assert_allclose(
        capped_offsets_cm(offsets_m), [[10, 10, -10], [5, -2, 8], [0, -10, 10]], rtol=1e-14
    )
    with pytest.raises(ok.OscarError, match="direction"):
        capped_offsets_cm(offsets_m, "radial")  # type: ignore[arg-type]
    with pytest.raises(ok.errors.UnknownName, match="offset cap"):
        PAPER_LAYOUT.replace(offset_cap="radial")
    # Another cap: the same rules at 30 cm (closed forms).
    np.testing.assert_allclose(
        capped_offsets_cm(offsets_m, "components", 30.0),
        [[30, 30, -30], [5, -2, 8], [0, -30, 10]],
        rtol=1e-14,
    )
    np.testing.assert_allclose(
        capped_offsets_cm(offsets_m, "direction", 30.0),
        [[30.0, 90 / 14, -180 / 14], [5.0, -2.0, 8.0], [0.0, -30.0, 10.0]],
        rtol=1e-14,
    )
    for bad in (0.0, -5.0, float("nan"), True, "30"):
        with pytest.raises(ok.OscarError, match="offset_cap_cm must be a number > 0"):
            PAPER_LAYOUT.replace(offset_cap_cm=bad)


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
@pytest.mark.parametrize("name", ["paper_direction", "paper_cap30"])
def test_the_offset_caps_on_every_back_end(robot, mode, name) -> None:
    """``paper_direction``: the offset inputs are the capped offset scaled as a whole;
    ``paper_cap30``: each component capped at 30 cm instead of 10. In every back-end, the
    one-arm API and the env; the compiled loops read them (hand mode: the fused loop), and
    they change what the networks do."""
    from oscar_kit.bench.workloads import moving_networks, protocol_batch
    from oscar_kit.controller import camera_offsets_m, capped_offsets_cm
    from oscar_kit.env import OscarReachEnv
    from oscar_kit.reach.engine import Lockstep

    layout = get_layout(name)
    cap, cap_cm = layout.offset_cap, layout.offset_cap_cm
    assert (cap, cap_cm) == (
        ("direction", 10.0) if name == "paper_direction" else ("components", 30.0)
    )
    assert get_layout(layout.to_dict()) == layout
    assert "offset_cap" not in PAPER_LAYOUT.to_dict()
    assert "offset_cap_cm" not in PAPER_LAYOUT.to_dict()
    assert layout.n_inputs == 9 and layout.hand_six_frame == "world"
    trials = protocol_batch(robot, seed=0).take(np.arange(0, 587, 5))
    rules = ReachRules(mode=mode, sensors=layout)
    for kernel in ("auto", "numpy"):
        w = World(robot, ok.paper_scenes(), kernel=kernel)
        seen = Lockstep(w, rules, trials.start_q, trials.target, trials.placement).inputs()
        raw = camera_offsets_m(seen.target - seen.hand, seen.camera_rotation)
        np.testing.assert_array_equal(seen.vector[:, :3], capped_offsets_cm(raw, cap, cap_cm))
        paper = Lockstep(
            w, ReachRules(mode=mode), trials.start_q, trials.target, trials.placement
        ).inputs()
        np.testing.assert_array_equal(seen.vector[:, 3:], paper.vector[:, 3:])
    far = np.max(np.abs(raw), axis=1) > 0.10
    assert far.any() and not np.array_equal(seen.vector[far, :3], paper.vector[far, :3])

    w_in, w_out = moving_networks(np.random.default_rng(3), len(trials))
    serial = _on_every_back_end(robot, w_in, w_out, trials, rules)
    paper_run = BatchedBackend(robot).run(w_in, w_out, trials, ReachRules(mode=mode))
    assert not np.array_equal(serial.final_q, paper_run.final_q)

    task = ok.ReachTask(robot, ok.paper_scene(0), rules=rules)
    obs = task.observe(robot.neutral(), np.array([0.9, 0.3, 0.4]), 0)
    assert (obs.offset_cap, obs.offset_cap_cm) == (cap, cap_cm)
    assert float(np.max(np.abs(obs.offset_camera_m))) * 100.0 > cap_cm
    assert float(np.max(np.abs(obs.vector[:3]))) == cap_cm
    np.testing.assert_array_equal(
        obs.vector[:3], capped_offsets_cm(obs.offset_camera_m[None], cap, cap_cm)[0]
    )
    env = OscarReachEnv(rules=rules, robot=robot)
    x, _ = env.reset(seed=2)
    assert env.observation_space.contains(x)


def test_the_hand_kernel_reads_the_paper_sensors_in_either_frame(robot) -> None:
    """``paper_camera`` and ``camera_proximity`` on the compiled hand move: what the trials see
    is numpy's bit for bit, step by step; noisy layouts and other sensors stay on numpy."""
    from oscar_kit.bench.workloads import protocol_batch
    from oscar_kit.reach.engine import Lockstep
    from oscar_kit.world.compiled import HAVE_NUMBA, HandKernel

    frames = {name: layout.paper_sensor_frame for name, layout in LAYOUTS.items()}
    assert frames == {
        "paper": "world",
        "arm": None,
        "arm_camera": None,
        "paper_20cm": None,
        "paper_camera": "body",
        "paper_proximity": "world",
        "camera_proximity": "body",
        "camera_20cm": None,
        "camera_30cm": None,
        "arm_camera_20cm": None,
        "arm_upper_camera_20cm": None,
        "paper_joints": "world",
        "camera_joints": "body",
        "paper_direction": "world",
        "camera_direction": "body",
        "paper_bias": "world",
        "camera_bias": "body",
        "paper_cap30": "world",
        "camera_cap30": "body",
    }
    # The compiled hand paths read the six hand sensors at any range (passed to the kernel).
    six = {name: layout.hand_six_frame for name, layout in LAYOUTS.items()}
    assert six == {**frames, "paper_20cm": "world", "camera_20cm": "body", "camera_30cm": "body"}
    assert get_layout("paper_camera").replace(name="copy").paper_sensor_frame == "body"
    assert get_layout("paper_camera").replace(dropout=0.1).paper_sensor_frame is None
    if not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    trials = protocol_batch(robot, seed=1).take(np.arange(0, 587, 2))
    slow, fast = World(robot, ok.paper_scenes(), kernel="numpy"), World(robot, ok.paper_scenes())
    for name in ("paper_camera", "camera_proximity", "camera_20cm"):
        rules = ReachRules(sensors=name)
        a = Lockstep(slow, rules, trials.start_q, trials.target, trials.placement)
        b = Lockstep(fast, rules, trials.start_q, trials.target, trials.placement)
        assert a.kernel is None and isinstance(b.kernel, HandKernel)
        # Noisy, they are read by the kernel too, and get their noise as the numpy path's.
        noisy = rules.replace(sensors=rules.sensors.replace(noise_cm=0.5, dropout=0.1, seed=2))
        c = Lockstep(slow, noisy, trials.start_q, trials.target, trials.placement)
        d = Lockstep(fast, noisy, trials.start_q, trials.target, trials.placement)
        assert c.kernel is None and isinstance(d.kernel, HandKernel)
        np.testing.assert_array_equal(d.inputs().sensors_cm, c.inputs().sensors_cm)
        rng = np.random.default_rng(7)
        seen_close = 0
        while a.running:
            sa, sb = a.inputs(), b.inputs()
            np.testing.assert_array_equal(sb.trial, sa.trial)
            np.testing.assert_array_equal(sb.sensors_cm, sa.sensors_cm)
            np.testing.assert_array_equal(sb.offset_cm, sa.offset_cm)
            clear = rules.sensors.range_cm if rules.sensors.reading == "distance" else 0.0
            seen_close += int((sa.sensors_cm != clear).sum())
            dq = rng.uniform(-1, 1, size=(len(sa), 3)) * np.radians(5.0)
            a.step(np.zeros(len(sa), dtype=bool), dq)
            b.step(np.zeros(len(sa), dtype=bool), dq)
        np.testing.assert_array_equal(b.result().final_q, a.result().final_q)
        np.testing.assert_array_equal(b.result().outcome, a.result().outcome)
        assert seen_close > 200  # the rays met boxes and the floor, not only free space


@pytest.mark.parametrize("reading", ["distance", "proximity"])
def test_a_shorter_range_reads_the_longer_ones_capped(robot, rng, reading) -> None:
    """The arm layout at 10 cm reads what the same rays at 20 cm read, capped (a distance) or
    less the ranges' difference (a proximity), in every paper scene; other layouts do not
    shorten it and their readings are not capped from it."""
    long = get_layout("arm_camera_20cm").replace(reading=reading)
    near = get_layout("arm_camera").replace(reading=reading)
    assert near.shortens(long) and not long.shortens(near) and not near.shortens(near)
    assert not long.shortens(long)  # the same range is not shorter
    assert long.at_range(0.1).shortens(long) and long.at_range(0.1).name == "arm_camera_20cm@10cm"
    assert near.shortens(long.replace(noise_cm=1.0, name="noisy"))  # names, noise aside
    assert not get_layout("paper_camera").shortens(long)  # fewer sites: not the same sensors
    assert not get_layout("arm").shortens(get_layout("arm_camera_20cm"))  # another frame
    world = World(robot, ok.paper_scenes())
    q = _configs(rng, 1500)
    scene = rng.integers(0, 12, 1500)
    _, _, far = _read(world, long, q, scene)
    _, _, want = _read(world, near, q, scene)
    far, want = long.encode(far), near.encode(want)
    seen = (far < 20.0) & (far > 10.0) if reading == "distance" else (far > 0.0) & (far < 10.0)
    assert seen.sum() > 50  # rays that only the longer range sees
    if reading == "distance":
        np.testing.assert_array_equal(near.cap_readings(far, long), want)
    else:  # (20 - d) - 10 against 10 - d: equal to rounding
        np.testing.assert_allclose(near.cap_readings(far, long), want, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(long.cap_readings(far, long), far)
    with pytest.raises(ok.errors.InvalidArgument, match="read at a shorter range"):
        get_layout("paper_camera").cap_readings(far, long)


@pytest.mark.parametrize("when_clear", [True, False])
def test_a_noisy_10cm_secondary_reads_the_20cm_noise_capped(robot, when_clear) -> None:
    """Under noise, the batched protocol gives a 10 cm secondary behind a 20 cm primary what
    the one-arm controller gives it: the 20 cm readings, their noise (continued from the
    primary's moves) and then the cap, not noise on the 10 cm readings (which would read
    10 + noise where a box is seen between 10 and 20 cm)."""
    from oscar_kit.controller import TwoStageController
    from oscar_kit.rollout.evaluate import evaluate_networks

    primary, secondary = ok.load_pretrained("primary"), ok.load_pretrained("secondary")
    far = get_layout("camera_20cm")
    primary = ok.ControllerNetwork(
        primary.labels, primary.weights, "primary", {**primary.metadata, "sensors": far.to_dict()}
    )
    noisy = far.replace(noise_cm=2.0, dropout=0.1, seed=5, noise_when_clear=when_clear)
    targets = ok.paper_targets().test[:6]
    rules = primary.rules.replace(sensors=noisy)
    fast = evaluate_networks(primary, secondary, robot=robot, targets=targets, rules=rules)
    both = TwoStageController(primary, secondary)
    slow = ok.evaluate(both, robot=robot, targets=targets, max_moves=80, sensors=noisy)
    for key in ("pct_within_10cm", "pct_within_1cm", "pct_collision", "mean_moves"):
        assert getattr(fast, key) == getattr(slow, key), key
    assert fast.mean_final_distance_cm == pytest.approx(slow.mean_final_distance_cm, 1e-9)
    # The view the protocol gives the secondary: the 20 cm sensors, capped.
    view = secondary.layout.reading_nearer(noisy)
    assert (view.range_m, view.read_range_m, view.noise_cm, view.seed) == (0.1, 0.2, 2.0, 5)
    assert view.read_longer().without_noise() == far.replace(name=view.name)
    assert SensorLayout.from_dict(view.to_dict()) == view
    assert view.without_noise().read_range_m is None
    with pytest.raises(ok.errors.InvalidArgument, match="longer than range_m"):
        far.replace(read_range_m=0.1)
    with pytest.raises(ok.errors.InvalidArgument, match="shorter range"):
        far.reading_nearer(secondary.layout)


def test_a_10cm_secondary_behind_a_20cm_primary(robot) -> None:
    """A secondary that reads its primary's sensors at a shorter range: the one-arm controller
    caps the primary's readings, the batched protocol reads at the secondary's range, and the
    two give the same report."""
    from oscar_kit.controller import TwoStageController
    from oscar_kit.rollout.evaluate import evaluate_networks

    primary, secondary = ok.load_pretrained("primary"), ok.load_pretrained("secondary")
    far = get_layout("camera_20cm")
    assert secondary.layout.shortens(far)
    primary = ok.ControllerNetwork(
        primary.labels, primary.weights, "primary", {**primary.metadata, "sensors": far.to_dict()}
    )
    both = TwoStageController(primary, secondary)
    assert both.rules is not None and both.rules.sensors.range_m == 0.2
    targets = ok.paper_targets().test[:6]
    fast = evaluate_networks(primary, secondary, robot=robot, targets=targets)
    slow = ok.evaluate(both, robot=robot, targets=targets, max_moves=80)
    assert fast.n_trials == slow.n_trials == 72 - fast.n_invalid_skipped
    for key in ("pct_within_10cm", "pct_within_1cm", "pct_collision", "mean_moves"):
        assert getattr(fast, key) == getattr(slow, key), key
    assert fast.mean_final_distance_cm == pytest.approx(slow.mean_final_distance_cm, 1e-9)
    # The secondary reads 10 cm: read at the primary's 20 cm instead, it ends elsewhere.
    uncapped = ok.ControllerNetwork(
        secondary.labels,
        secondary.weights,
        "secondary",
        {**secondary.metadata, "sensors": far.to_dict()},
    )
    other = evaluate_networks(primary, uncapped, robot=robot, targets=targets)
    assert other.mean_final_distance_cm != pytest.approx(fast.mean_final_distance_cm, 1e-6)
    # A secondary of a longer range than its primary's, or of other sensors, is refused.
    with pytest.raises(ok.errors.InvalidArgument, match="reads one layout"):
        TwoStageController(ok.load_pretrained("primary"), uncapped)
    with pytest.raises(ok.errors.InvalidArgument, match="reads sensor layout"):
        evaluate_networks(
            primary,
            secondary,
            robot=robot,
            targets=targets,
            rules=primary.rules.replace(sensors=get_layout("paper_20cm")),
        )
