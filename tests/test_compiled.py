"""The compiled hand-mode move equals the numpy world bit for bit, and falls back where it must;
the fused trial loop (the network's forward pass compiled with the move) equals it to rounding,
with every outcome and move count identical."""

from __future__ import annotations

import numpy as np
import pytest

import oscar_kit as ok
from baselines import DLSController
from oscar_kit.bench.workloads import moving_networks, protocol_batch
from oscar_kit.controller import decode_actions
from oscar_kit.errors import DependencyNotInstalled
from oscar_kit.evaluation import protocol_trials
from oscar_kit.reach.rules import ReachRules
from oscar_kit.rollout import BatchedBackend, BatchResult
from oscar_kit.world import World
from oscar_kit.world.compiled import HAVE_NUMBA, ArmKernel, row_norms

from .corpus import check_protocol_corpus
from .corpus import equal_to_rounding as _equal_to_rounding

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")

FIELDS = ("outcome", "score", "final_distance_cm", "start_distance_cm", "moves", "final_q")


def _identical(a: BatchResult, b: BatchResult) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


@pytest.fixture(scope="module")
def backends(robot):
    return BatchedBackend(robot, kernel="numpy"), BatchedBackend(
        robot, kernel="compiled", fused=False
    )


@pytest.fixture(scope="module")
def fused(robot):
    backend = BatchedBackend(robot, kernel="compiled")
    assert backend.fused
    return backend


@pytest.mark.parametrize("joint_limits", ["saturate", "end"])
def test_fused_loop_equals_the_step_loop_to_rounding(
    robot, backends, fused, joint_limits: str
) -> None:
    numpy_path, _ = backends
    check_protocol_corpus(robot, numpy_path, fused, "hand", joint_limits, _equal_to_rounding)


@pytest.mark.parametrize(
    ("sensors", "when_clear"),
    [("paper", True), ("paper_camera", True), ("camera_proximity", True), ("paper_camera", False)],
)
def test_fused_loop_reads_noisy_sensors_as_the_step_loop(
    robot, backends, fused, sensors, when_clear
) -> None:
    """Sensor noise and dropout on the fused loop: each trial's own noise, applied to the
    distances before the reading (on clear ones too, or not: ``noise_when_clear``), as the
    numpy step loop applies it (equal to rounding); and the noise changes what the networks
    do."""
    numpy_path, _ = backends
    trials = protocol_batch(robot, seed=0)
    w_in, w_out = moving_networks(np.random.default_rng(9), len(trials))
    layout = ok.world.layout.get_layout(sensors).replace(
        noise_cm=2.0, dropout=0.1, seed=3, noise_when_clear=when_clear
    )
    rules = ReachRules(mode="hand", sensors=layout)
    want = numpy_path.run(w_in, w_out, trials, rules)
    assert len(_equal_to_rounding(fused.run(w_in, w_out, trials, rules), want)) == 0
    clean = fused.run(w_in, w_out, trials, rules.replace(sensors=layout.without_noise()))
    moved = np.any(np.abs(clean.final_q - want.final_q) > 1e-6, axis=1)
    # Noise on what is seen only moves fewer trials: those that come near a box or the floor.
    assert moved.sum() > len(trials) // (4 if when_clear else 10), moved.sum()


@pytest.mark.parametrize(
    ("sensors", "joint_limits"),
    [
        ("paper_camera", "saturate"),
        ("paper_camera", "end"),
        ("camera_proximity", "saturate"),
        ("camera_20cm", "saturate"),
    ],
)
def test_fused_loop_reads_the_hand_frame_sensors(
    robot, backends, fused, sensors: str, joint_limits: str
) -> None:
    """The paper's six sensors along the hand's axes (they turn with it) run on the fused loop,
    equal to the numpy step loop to rounding; noisy ones too (below)."""
    numpy_path, compiled = backends
    rules = ReachRules(mode="hand", sensors=sensors)
    assert fused.per_trial_cost(rules) and not compiled.per_trial_cost(rules)
    assert fused.per_trial_cost(rules.replace(sensors=rules.sensors.replace(noise_cm=0.5)))
    check_protocol_corpus(
        robot, numpy_path, fused, "hand", joint_limits, _equal_to_rounding, sensors
    )
    # The corpus's sensors see the boxes and the floor, or the equality would prove little.
    floor, boxes = _sightings(numpy_path, protocol_batch(robot, seed=0), rules)
    assert floor > 100 and boxes > 100


def _sightings(backend: BatchedBackend, trials, rules: ReachRules) -> tuple[int, int]:
    """Readings below the range on the floor and on boxes along the step loop's trials of the
    corpus's first moving networks (a reading is the floor's where it is the distance to the
    floor plane along its ray)."""
    from oscar_kit.network import forward
    from oscar_kit.reach.engine import Lockstep

    w_in, w_out = moving_networks(np.random.default_rng(3), len(trials))
    run = Lockstep(backend.world, rules, trials.start_q, trials.target, trials.placement)
    dirs = np.array(rules.sensors.sites[0].directions)
    radius = backend.world.sensors.hand_radius_m
    floor = boxes = 0
    while run.running:
        seen = run.inputs()
        dist = seen.sensors_cm
        if rules.sensors.reading == "proximity":
            dist = rules.sensors.range_cm - seen.sensors_cm
        ray = np.einsum("nij,sj->nsi", seen.camera_rotation, dirs)  # (n, 6, 3) world
        oz = seen.hand[:, None, 2] + radius * ray[..., 2]
        down = ray[..., 2] < 0
        to_floor = np.where(down, oz / -np.where(down, ray[..., 2], -1.0), np.inf) * 100.0
        near = dist < rules.sensors.range_cm
        on_floor = near & np.isclose(dist, to_floor, rtol=0, atol=1e-9)
        floor += int(on_floor.sum())
        boxes += int((near & ~on_floor).sum())
        out = forward(w_in[seen.trial], w_out[seen.trial], seen.vector)
        run.step(*decode_actions(out, rules.step_limit_rad))
    return floor, boxes


@pytest.mark.parametrize("sensors", ["paper_camera", "camera_proximity", "camera_20cm"])
def test_compiled_hand_frame_batches_equal_numpy(robot, backends, sensors: str) -> None:
    """The lock-step loop with the compiled move and hand-frame sensors is numpy's bit for bit."""
    numpy_path, compiled = backends
    trials = protocol_batch(robot, seed=0)
    w_in, w_out = moving_networks(np.random.default_rng(3), len(trials))
    rules = ReachRules(mode="hand", sensors=sensors)
    _identical(compiled.run(w_in, w_out, trials, rules), numpy_path.run(w_in, w_out, trials, rules))


def test_fused_loop_stops_on_non_finite_outputs(robot, fused) -> None:
    trials = protocol_batch(robot, seed=0).take(np.arange(6))
    w_in, w_out = moving_networks(np.random.default_rng(1), len(trials))
    w_out = w_out.copy()
    w_out[4, 0, :] = 1e308  # finite weights whose sum overflows
    with pytest.raises(ok.OscarError, match="trial 4: network outputs must be finite"):
        fused.run(w_in, w_out, trials, mode="hand")
    with pytest.raises(ok.OscarError, match="trial 4: network outputs must be finite"):
        BatchedBackend(robot, kernel="numpy").run(w_in, w_out, trials, mode="hand")


@pytest.mark.parametrize("joint_limits", ["saturate", "end"])
def test_compiled_batches_equal_numpy(robot, backends, joint_limits: str) -> None:
    numpy_path, compiled = backends
    trials = protocol_batch(robot, seed=0)
    w_in, w_out = moving_networks(np.random.default_rng(3), len(trials))
    want = numpy_path.run(w_in, w_out, trials, mode="hand", joint_limits=joint_limits)
    got = compiled.run(w_in, w_out, trials, mode="hand", joint_limits=joint_limits)
    assert compiled.world.kernel("hand") is not None
    _identical(got, want)
    counts = want.counts()
    # The corpus exercises every way a trial can end, or equality would prove little.
    assert counts["collision"] > 20 and counts["illegal"] > 20 and counts["max_moves"] > 20


def test_shipped_networks_and_the_secondary_step_limit(robot, backends) -> None:
    numpy_path, compiled = backends
    trials = protocol_batch(robot, seed=1)
    for stage in ("primary", "secondary"):
        net = ok.load_pretrained(stage, mode="hand")
        rules = net.rules.replace(mode="hand")
        _identical(
            compiled.run(net.w_in, net.w_out, trials, rules),
            numpy_path.run(net.w_in, net.w_out, trials, rules),
        )


def test_stopping_networks_and_batches_of_one(robot, backends) -> None:
    numpy_path, compiled = backends
    trials = protocol_batch(robot, seed=2).take(np.arange(40))
    w_in, w_out = moving_networks(np.random.default_rng(5), len(trials))
    w_out = w_out.copy()
    w_out[::2, 6] = np.abs(w_out[::2, 6])  # some override units come on
    want = numpy_path.run(w_in, w_out, trials, mode="hand")
    assert want.counts()["stopped"] > 0
    _identical(compiled.run(w_in, w_out, trials, mode="hand"), want)
    for i in range(0, 40, 7):
        one = trials.take([i])
        _identical(compiled.run(w_in[i], w_out[i], one, mode="hand"), want.take([i]))


@pytest.mark.parametrize("mode", ["hand", "full_arm"])
def test_task_episodes_equal_with_any_controller(robot, mode: str) -> None:
    """Recorded episodes of both compiled moves (the refused configuration and its contacts
    included)."""
    scene = ok.paper_scene(4)
    fast = ok.ReachTask(robot, scene, mode=mode, kernel="compiled")
    slow = ok.ReachTask(robot, scene, mode=mode, kernel="numpy")
    dls = DLSController(robot)
    trials, _ = protocol_trials(robot, 0, placements=[4], scenes=[scene])
    outcomes = set()
    for t in trials[:25]:
        a = fast.rollout(dls, t.start_q, t.target)
        b = slow.rollout(dls, t.start_q, t.target)
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.hand, b.hand)
        assert (a.outcome, a.score, a.final_distance_cm) == (
            b.outcome,
            b.score,
            b.final_distance_cm,
        )
        assert (a.blocked_q is None) == (b.blocked_q is None)
        if b.blocked_q is not None:
            np.testing.assert_array_equal(a.blocked_q, b.blocked_q)
        assert a.contacts == b.contacts
        outcomes.add(a.outcome)
    assert len(outcomes) >= 2


def test_where_the_compiled_move_does_not_apply(robot) -> None:
    ball = ok.Scene([__import__("trimesh").creation.icosphere(radius=0.1)], floor=True)
    auto = World(robot, [ball])
    assert auto.kernel("hand") is None  # a mesh obstacle: the numpy path runs
    # Full-arm mode has its own compiled move (tests/test_compiled_arm.py).
    assert isinstance(World(robot, [ok.paper_scene(0)]).kernel("full_arm"), ArmKernel)
    assert World(robot, [ok.paper_scene(0)], kernel="numpy").kernel("hand") is None
    with pytest.raises(DependencyNotInstalled, match="kernel='auto'"):
        World(robot, [ball], kernel="compiled").kernel("hand")
    with pytest.raises(ok.OscarError, match="kernel"):
        World(robot, [ball], kernel="fast")  # type: ignore[arg-type]


def test_row_norms_are_numpys(rng) -> None:
    d = rng.normal(size=(5000, 3)) * rng.uniform(1e-3, 10.0, size=(5000, 1))
    fast = row_norms(d)
    assert fast is not None
    np.testing.assert_array_equal(fast, [float(np.linalg.norm(x)) for x in d])


def test_row_norms_sum_in_either_order_a_blas_may_use(rng) -> None:
    # The order numpy's norm sums in is its BLAS's and differs between CPUs: the kernel has
    # both, each equal to its exact-rounding reference on every machine.
    from oscar_kit.world import _kernels
    from oscar_kit.world.compiled import _fma_py

    d = rng.normal(size=(300, 3)) * rng.uniform(1e-3, 10.0, size=(300, 1))
    fused, plain = np.empty(len(d)), np.empty(len(d))
    _kernels._row_norms(d, fused, True)
    _kernels._row_norms(d, plain, False)
    np.testing.assert_array_equal(
        fused, [np.sqrt(_fma_py(x[2], x[2], _fma_py(x[1], x[1], x[0] * x[0]))) for x in d]
    )
    np.testing.assert_array_equal(plain, np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + d[:, 2] ** 2))
    assert np.any(fused != plain)  # the data tell the two orders apart


def test_dead_band_is_one_value_and_decides_ties_alike(robot, backends, fused) -> None:
    from oscar_kit.controller import DEAD_BAND, decode_action
    from oscar_kit.world import _kernels

    assert _kernels.dead_band == DEAD_BAND
    tiny, clear = 0.1 * DEAD_BAND, 10.0 * DEAD_BAND
    a = decode_action([tiny, 1.0, -tiny, 1.0, clear, 1.0, tiny], 0.1)
    assert not a.stop and a.dq.tolist() == [0.0, 0.0, 0.1]
    assert decode_action([0, 1, 0, 1, 0, 1, clear], 0.1).stop
    # A network whose first direction unit sits inside the band (here a constant 0.5e-9, as
    # the few 1e-16 a unit fed by saturated hidden units sums to) does not turn that joint,
    # on either back-end.
    numpy_path, _ = backends
    trials = protocol_batch(robot, seed=0)
    w_in = np.zeros((16, 9))
    w_in[8:, 3:] = -80.0  # half the hidden units far off on the six sensors (0..10 cm each)
    w_in[:8, 3:] = 80.0  # half saturated on (exactly 1)
    w_out = np.zeros((7, 16))
    w_out[0, 0] = 0.5 * DEAD_BAND  # dir1: inside the band
    w_out[1, :8] = 5.0  # mag1 saturated on
    w_out[2, :8], w_out[3, :8] = 1.0, 5.0  # joint 2 turns
    w_out[6, :] = -1.0
    a = fused.run(w_in, w_out, trials, mode="hand")
    b = numpy_path.run(w_in, w_out, trials, mode="hand")
    assert len(_equal_to_rounding(a, b)) == 0  # no trial apart, none excused
    start = np.asarray(trials.start_q)
    np.testing.assert_array_equal(a.final_q[:, 0], start[:, 0])  # joint 1 never turned
