"""Rollout back-ends: the batched engine against the serial reference, and its parts.

* equivalence: the batched rollout gives the serial rollout's outcome, score, moves and final
  configuration on > 1000 trials per collision mode (test-protocol trials, SANE-initial random
  networks and networks that move), with every outcome occurring;
* batch-size independence: a trial's result is the same alone, in a batch of 7, in a batch of
  200, in another order and in other chunk sizes;
* parts against independent references: vectorised kinematics against Pinocchio, body poses
  and floor heights against ``CollisionChecker``, sensors against ``ProximitySensors``,
  contacts against ``CollisionChecker.check``, the broad-phase geometry against brute force
  and python-fcl;
* the secondary stage against ``TwoStageController``, the registry contract, the MuJoCo
  reference model against the URDF model, and the benchmark's report.
"""

from __future__ import annotations

import importlib
import json
import math

import fcl
import numpy as np
import pytest
import trimesh

import oscar_kit as ok
from oscar_kit.bench.workloads import moving_networks, protocol_batch, random_networks
from oscar_kit.controller import TwoStageController
from oscar_kit.errors import InvalidArgument, InvalidConfiguration, UnknownMode, UnknownName
from oscar_kit.network import ControllerNetwork, decode_neurons
from oscar_kit.reach import ReachRules
from oscar_kit.rollout import (
    BACKENDS,
    BatchedBackend,
    BatchResult,
    SerialBackend,
    TrialBatch,
    make_backend,
    run_secondary,
)
from oscar_kit.task import OUTCOMES
from oscar_kit.world.contacts import BatchContacts
from oscar_kit.world.geometry import (
    capsule_box_separated,
    point_segment_distance,
    segment_distance,
    to_box_frame,
)
from oscar_kit.world.kinematics import ChainKinematics, pinocchio_joint_transforms
from oscar_kit.world.sensors import BatchSensors

from .corpus import scene_trials

ROLLOUT_MODULES = [
    "oscar_kit.rollout",
    "oscar_kit.world.arrays",
    "oscar_kit.rollout.base",
    "oscar_kit.rollout.batched",
    "oscar_kit.bench.rollout",
    "oscar_kit.world.contacts",
    "oscar_kit.world.geometry",
    "oscar_kit.world.kinematics",
    "oscar_kit.world.motion",
    "oscar_kit.bench.mujoco_reference",
    "oscar_kit.rollout.registry",
    "oscar_kit.rollout.secondary",
    "oscar_kit.world.sensors",
    "oscar_kit.rollout.serial",
    "oscar_kit.bench.workloads",
    "oscar_kit.world",
    "oscar_kit.world.model",
    "oscar_kit.reach",
    "oscar_kit.reach.engine",
    "oscar_kit.reach.episode",
    "oscar_kit.reach.results",
    "oscar_kit.reach.rules",
    "oscar_kit.reach.starts",
    "oscar_kit.world.compiled",
]


def test_moved_names_warn_and_resolve() -> None:
    import oscar_kit.rollout as rollout

    with pytest.warns(DeprecationWarning, match="oscar_kit.world.contacts"):
        assert rollout.BatchContacts is BatchContacts
    with pytest.raises(AttributeError):
        rollout.NoSuchName  # noqa: B018


@pytest.fixture(scope="module")
def trials(robot: ok.Oscar6) -> TrialBatch:
    return protocol_batch(robot, seed=0)


@pytest.fixture(scope="module")
def serial(robot: ok.Oscar6) -> SerialBackend:
    return SerialBackend(robot)


@pytest.fixture(scope="module")
def batched(robot: ok.Oscar6) -> BatchedBackend:
    """The step loop (bit-exact); the default fused loop is checked to its tolerance."""
    return BatchedBackend(robot, fused=False)


@pytest.fixture(scope="module")
def fused(robot: ok.Oscar6) -> BatchedBackend:
    return BatchedBackend(robot)


def assert_same(a: BatchResult, b: BatchResult) -> None:
    """Same outcome and moves, scores within 1e-12, the same final configurations."""
    assert np.array_equal(a.outcome, b.outcome)
    assert np.array_equal(a.moves, b.moves)
    assert np.max(np.abs(a.score - b.score), initial=0.0) <= 1e-12
    assert np.max(np.abs(a.final_distance_cm - b.final_distance_cm), initial=0.0) <= 1e-10
    assert np.max(np.abs(a.start_distance_cm - b.start_distance_cm), initial=0.0) <= 1e-10
    assert np.max(np.abs(a.final_q - b.final_q), initial=0.0) <= 1e-12


def assert_identical(a: BatchResult, b: BatchResult) -> None:
    for name in ("outcome", "score", "final_distance_cm", "start_distance_cm", "moves", "final_q"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


# ---------------------------------------------------------------------------- API
@pytest.mark.parametrize("name", ROLLOUT_MODULES)
def test_star_import_matches_all(name: str) -> None:
    module = importlib.import_module(name)
    namespace: dict[str, object] = {}
    exec(f"from {name} import *", namespace)
    exported = {k for k in namespace if k != "__builtins__"}
    assert exported == set(module.__all__)
    assert len(module.__all__) == len(set(module.__all__))


def test_from_matrices_round_trip(rng: np.random.Generator) -> None:
    w_in, w_out = random_networks(rng, 1)
    net = ControllerNetwork.from_matrices(w_in[0], w_out[0], "secondary")
    assert np.array_equal(net.w_in, w_in[0]) and np.array_equal(net.w_out, w_out[0])
    assert net.step_limit_deg == 1.0
    with pytest.raises(InvalidArgument, match="shape"):
        ControllerNetwork.from_matrices(w_in[0].T, w_out[0])


# ---------------------------------------------------------------------------- parts
def test_kinematics_matches_pinocchio(robot: ok.Oscar6, rng: np.random.Generator) -> None:
    kin = ChainKinematics(robot)
    q = rng.uniform(robot.lower, robot.upper, size=(300, robot.nq))
    q[:100, 3:] = 0.0  # the reach task's wrist
    joints = kin.joint_transforms(q)
    links = kin.link_transforms(q)
    hands = kin.hand_position(q)
    worst = 0.0
    for i in range(len(q)):
        worst = max(worst, float(np.abs(joints[i] - pinocchio_joint_transforms(robot, q[i])).max()))
        for name, pose in robot.link_transforms(q[i]).items():
            worst = max(worst, float(np.abs(links[name][i] - pose).max()))
        worst = max(worst, float(np.abs(hands[i] - robot.hand_position(q[i])).max()))
    assert worst <= 1e-12
    # On this build the operations are Pinocchio's own, to the bit (the rollout relies on it).
    assert worst == 0.0


def test_kinematics_rejects_bad_input(robot: ok.Oscar6) -> None:
    kin = ChainKinematics(robot)
    with pytest.raises(InvalidConfiguration, match="shape"):
        kin.hand_position(np.zeros(6))
    with pytest.raises(InvalidConfiguration, match="finite"):
        kin.hand_position(np.full((1, 6), np.nan))


@pytest.mark.parametrize("mode", ok.MODES)
def test_body_poses_and_floor_match_checker(
    robot: ok.Oscar6, rng: np.random.Generator, mode: str
) -> None:
    scene = ok.paper_scene(4)
    contacts = BatchContacts(robot, [scene], mode)
    checker = ok.CollisionChecker(robot, scene, mode)
    q = rng.uniform(robot.lower, robot.upper, size=(200, robot.nq))
    poses = contacts.body_poses(q, camera=True)
    low = contacts.lowest_z(poses)
    for i in range(len(q)):
        checker._place(q[i])
        assert np.array_equal(poses.camera_rotation[i], robot.camera_rotation(q[i]))
        for b, body in enumerate(checker.bodies):
            assert np.array_equal(poses.rotation[i, b], body.rotation)
            assert np.array_equal(poses.translation[i, b], body.translation)
            assert low[i, b] == (math.inf if body.floor_exempt else body.lowest_z())


def _hands_near_boxes(
    rng: np.random.Generator, scenes: list[ok.Scene], n: int
) -> tuple[np.ndarray, np.ndarray]:
    index = rng.integers(0, len(scenes), size=n)
    centers = np.array([s.obstacles[0].mesh.centroid for s in (scenes[k] for k in index)])
    hands = centers + rng.uniform(-0.35, 0.35, size=(n, 3))
    hands[: n // 5, 2] = rng.uniform(-0.02, 0.2, size=n // 5)  # near and below the floor
    return hands, index


def test_sensors_match_serial(rng: np.random.Generator) -> None:
    scenes = [
        *ok.paper_scenes(),
        ok.Scene(
            [
                ok.box((0.6, 0.1, 0.4), (0.2, 0.3, 0.1), yaw=0.3, name="a"),
                ok.box((0.5, -0.3, 0.2), (0.1,) * 3, name="b"),
            ]
        ),
        ok.Scene(
            [
                trimesh.creation.icosphere(subdivisions=2, radius=0.15).apply_translation(
                    (0.6, 0, 0.4)
                )
            ]
        ),
        ok.Scene([ok.box((0.6, 0.0, 0.3), (0.2, 0.2, 0.2))], floor=False),
    ]
    sensors = BatchSensors(scenes)
    hands, index = _hands_near_boxes(rng, scenes, 3000)
    order = np.argsort(index, kind="stable")
    for idx in (index, index[order]):
        h = hands if idx is index else hands[order]
        got = sensors.read_cm(h, idx)
        reference = [ok.ProximitySensors(s) for s in scenes]
        want = np.array([reference[k].read_cm(p) for p, k in zip(h, idx, strict=True)])
        assert np.array_equal(got, want)
    assert (got < 10.0).mean() > 0.1 and (got == 10.0).mean() > 0.1


@pytest.mark.parametrize("mode", ok.MODES)
def test_contacts_match_checker(robot: ok.Oscar6, rng: np.random.Generator, mode: str) -> None:
    scenes = list(ok.paper_scenes())
    contacts = BatchContacts(robot, scenes, mode)
    checkers = [ok.CollisionChecker(robot, s, mode) for s in scenes]
    q = np.zeros((1500, robot.nq))
    q[:, :3] = rng.uniform(robot.lower[:3], robot.upper[:3], size=(1500, 3))
    q[:300, 3:] = rng.uniform(robot.lower[3:], robot.upper[3:], size=(300, 3))
    scene = rng.integers(0, len(scenes), size=len(q))
    floor, touch = contacts.contacts(q, scene)
    reports = [checkers[k].check(qi) for qi, k in zip(q, scene, strict=True)]
    assert np.array_equal(floor, [r.floor for r in reports])
    assert np.array_equal(touch, [r.obstacle or r.self_collision for r in reports])
    assert touch.sum() >= 5 and floor.sum() >= 50


def test_segment_distance_against_minimisation(rng: np.random.Generator) -> None:
    n = 20000
    ca, ha, cb, hb = (rng.normal(size=(n, 3)) for _ in range(4))
    ha[:500] = 0.0
    hb[500:1000] = 0.0
    hb[1000:3000] = ha[1000:3000] * rng.uniform(-2, 2, size=(2000, 1)) + 1e-9 * rng.normal(
        size=(2000, 3)
    )
    d = segment_distance(ca, ha, cb, hb)
    lo, hi = np.zeros(n), np.ones(n)

    def g(s: np.ndarray) -> np.ndarray:
        return point_segment_distance(ca - ha + 2 * ha * s[:, None], cb - hb, 2 * hb)

    for _ in range(80):  # ternary search of the convex distance along the first segment
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        left = g(m1) > g(m2)
        lo, hi = np.where(left, m1, lo), np.where(left, hi, m2)
    true = np.minimum.reduce([g(lo), g(np.zeros(n)), g(np.ones(n))])
    assert np.all(d <= true + 1e-7)  # never farther than they are (the broad phase relies on it)
    assert np.all(d >= true - 1e-9)


def test_capsule_box_separation_is_conservative(rng: np.random.Generator) -> None:
    box_obj = fcl.CollisionObject(fcl.Box(0.3, 0.2, 0.4), fcl.Transform())
    half = np.array([0.15, 0.1, 0.2])
    request = fcl.CollisionRequest()
    separated_count = 0
    for _ in range(3000):
        radius = float(rng.uniform(0.01, 0.1))
        length = float(rng.uniform(0.0, 0.6))
        center = rng.uniform(-0.5, 0.5, size=3)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        z = np.array([0.0, 0.0, 1.0])
        rot = trimesh.geometry.align_vectors(z, axis)[:3, :3]
        cyl = fcl.CollisionObject(fcl.Cylinder(radius, length), fcl.Transform(rot, center))
        touching = fcl.collide(cyl, box_obj, request, fcl.CollisionResult()) > 0
        m = to_box_frame(center, np.eye(3))
        h = to_box_frame(axis * 0.5 * length, np.eye(3))
        apart = bool(capsule_box_separated(m, h, np.array(radius), half))
        assert not (apart and touching)
        separated_count += apart
    assert separated_count > 500


# ---------------------------------------------------------------------------- equivalence
@pytest.mark.parametrize("mode", ok.MODES)
def test_batched_equals_serial(
    trials: TrialBatch,
    serial: SerialBackend,
    batched: BatchedBackend,
    fused: BatchedBackend,
    mode: str,
) -> None:
    n = len(trials)
    w_rand = random_networks(np.random.default_rng(11), n)
    # Moving networks make many more moves; in full-arm mode (the serial reference walks every
    # sub-step) they run 12 moves on 413 trials, so that the test stays fast.
    m = n if mode == "hand" else 1000 - n
    moving_moves = 40 if mode == "hand" else 12
    w_move = moving_networks(np.random.default_rng(12), m)
    sub = trials.take(slice(0, m))
    counts = dict.fromkeys(OUTCOMES, 0)
    total = 0
    for (w_in, w_out), batch, moves in ((w_rand, trials, 40), (w_move, sub, moving_moves)):
        kwargs = {"mode": mode, "step_limit_deg": 5.0, "max_moves": moves}
        want = serial.run(w_in, w_out, batch, **kwargs)
        got = batched.run(w_in, w_out, batch, **kwargs)
        assert_same(got, want)
        assert_identical(got, want)  # in fact to the bit
        # The default (fused, hand mode) loop: every outcome and move count, and the
        # configurations to 1e-9 rad (its forward pass rounds differently).
        quick = fused.run(w_in, w_out, batch, **kwargs)
        assert np.array_equal(quick.outcome, want.outcome)
        assert np.array_equal(quick.moves, want.moves)
        assert np.max(np.abs(quick.final_q - want.final_q), initial=0.0) <= 1e-9
        for name, c in want.counts().items():
            counts[name] += c
        total += len(batch)
    assert total >= 1000
    for name in OUTCOMES:
        assert counts[name] >= 20, counts


@pytest.mark.parametrize("mode", ok.MODES)
def test_benchmark_workload_equal_serial(
    robot: ok.Oscar6, serial: SerialBackend, batched: BatchedBackend, mode: str
) -> None:
    """The benchmark's trials: one box, networks that keep moving into it and the floor."""
    from oscar_kit.bench.workloads import single_scene_batch

    batch = single_scene_batch(robot, 60)
    w_in, w_out = moving_networks(np.random.default_rng(0), 60)
    kwargs = {"mode": mode, "step_limit_deg": 5.0, "max_moves": 25}
    want = serial.run(w_in, w_out, batch, **kwargs)
    assert_identical(batched.run(w_in, w_out, batch, **kwargs), want)
    assert want.counts()["collision"] > 0 and want.counts()["illegal"] > 0


def test_secondary_stage(
    trials: TrialBatch, serial: SerialBackend, batched: BatchedBackend
) -> None:
    rng = np.random.default_rng(3)
    sub = trials.take(slice(0, 60))
    w_in, w_out = moving_networks(rng, 1)
    primary = ControllerNetwork.from_matrices(w_in[0], w_out[0])
    s_in, s_out = random_networks(rng, len(sub))
    for mode in ok.MODES:
        want = run_secondary(serial, primary, s_in, s_out, sub, ReachRules.secondary(mode))
        got = run_secondary(
            batched, (w_in[0], w_out[0]), s_in, s_out, sub, ReachRules.secondary(mode)
        )
        assert_identical(got.primary, want.primary)
        assert_identical(got.secondary, want.secondary)
        assert np.array_equal(got.handed_over, want.handed_over)
        assert got.handed_over.any() and not got.handed_over.all()
        robot = serial.robot
        for i in range(len(sub)):
            if i % 4:
                continue
            task = ok.ReachTask(robot, ok.paper_scene(int(sub.placement[i])), mode, max_moves=80)
            second = ControllerNetwork.from_matrices(s_in[i], s_out[i], "secondary")
            ep = task.rollout(TwoStageController(primary, second), sub.start_q[i], sub.target[i])
            assert np.array_equal(ep.q[-1], got.secondary.final_q[i])
            assert ep.final_distance_cm == pytest.approx(got.secondary.final_distance_cm[i])
        started = got.handed_over
        assert np.allclose(
            got.secondary.start_distance_cm[started], got.primary.final_distance_cm[started]
        )
        # As the evolution's TrialRunner: the secondary also runs after a refused move.
        always = run_secondary(
            batched, primary, s_in, s_out, sub, ReachRules.secondary(mode), handover="always"
        )
        assert always.handed_over.all()
        assert_identical(always.secondary.take(started), got.secondary.take(started))
        refused = np.flatnonzero(~started)
        again = batched.run(
            s_in[refused], s_out[refused], got.trials.take(refused), mode=mode, step_limit_deg=1.0
        )
        assert_identical(always.secondary.take(refused), again)
    with pytest.raises(UnknownName, match="always"):
        run_secondary(batched, primary, s_in, s_out, sub, handover="never")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- independence
@pytest.mark.parametrize("mode", ok.MODES)
@pytest.mark.parametrize("fused_loop", [False, True])
def test_batch_size_independence(
    robot: ok.Oscar6, trials: TrialBatch, mode: str, fused_loop: bool
) -> None:
    batched = BatchedBackend(robot, fused=fused_loop)
    rng = np.random.default_rng(21)
    pick = rng.choice(len(trials), size=200, replace=False)
    batch = trials.take(pick)
    w_in = np.concatenate([random_networks(rng, 100)[0], moving_networks(rng, 100)[0]])
    w_out = np.concatenate([random_networks(rng, 100)[1], moving_networks(rng, 100)[1]])
    kwargs = {"mode": mode, "step_limit_deg": 5.0}
    full = batched.run(w_in, w_out, batch, **kwargs)
    assert set(full.outcome.tolist()) == set(range(len(OUTCOMES)))
    sevens = BatchResult.concatenate(
        [
            batched.run(w_in[s : s + 7], w_out[s : s + 7], batch.take(slice(s, s + 7)), **kwargs)
            for s in range(0, 200, 7)
        ]
    )
    assert_identical(sevens, full)
    for i in range(0, 200, 13):
        alone = batched.run(w_in[i], w_out[i], batch.take([i]), **kwargs)
        assert_identical(alone, full.take([i]))
    order = rng.permutation(200)
    shuffled = batched.run(w_in[order], w_out[order], batch.take(order), **kwargs)
    assert_identical(shuffled, full.take(order))
    chunked = BatchedBackend(robot, chunk_size=16, fused=fused_loop).run(
        w_in, w_out, batch, **kwargs
    )
    assert_identical(chunked, full)


# ---------------------------------------------------------------------------- contract
@pytest.mark.parametrize("name", sorted(BACKENDS))
def test_backend_contract(robot: ok.Oscar6, trials: TrialBatch, name: str) -> None:
    backend = make_backend(name, robot)
    rng = np.random.default_rng(5)
    sub = trials.take(slice(0, 12))
    w_in, w_out = moving_networks(rng, 1)
    one = backend.run(w_in[0], w_out[0], sub, mode="hand", step_limit_deg=5.0)
    many = backend.run(
        np.repeat(w_in, 12, axis=0),
        np.repeat(w_out, 12, axis=0),
        sub,
        mode="hand",
        step_limit_deg=5.0,
    )
    assert_identical(one, many)
    assert len(one) == 12 and one.final_q.shape == (12, robot.nq)
    assert sum(one.counts().values()) == 12
    assert one.outcome_names()[0] in OUTCOMES
    odd = backend.run(w_in[0], w_out[0], sub, mode="hand", step_limit_deg=2.5, max_moves=3)
    assert np.all(odd.moves <= 3)
    empty = backend.run(
        w_in[0], w_out[0], trials.take(slice(0, 0)), mode="hand", step_limit_deg=5.0
    )
    assert len(empty) == 0
    with pytest.raises(UnknownMode, match="full_arm"):
        backend.run(w_in[0], w_out[0], sub, mode="arm", step_limit_deg=5.0)  # type: ignore[arg-type]
    with pytest.raises(InvalidArgument, match="shape"):
        backend.run(w_in[:, :, :8], w_out, sub, mode="hand", step_limit_deg=5.0)
    with pytest.raises(InvalidArgument, match="max_moves"):
        backend.run(w_in[0], w_out[0], sub, mode="hand", step_limit_deg=5.0, max_moves=0)
    with pytest.raises(InvalidArgument, match="placement"):
        bad = TrialBatch(np.full(12, 12), sub.start_q, sub.target)
        backend.run(w_in[0], w_out[0], bad, mode="hand", step_limit_deg=5.0)
    blocked = np.array(sub.start_q)
    blocked[3, 1] = 3.0  # outside joint 2's limits
    with pytest.raises(InvalidConfiguration):
        backend.run(w_in[0], w_out[0], sub.with_start(blocked), mode="hand", step_limit_deg=5.0)


def test_trial_batch_validation(trials: TrialBatch) -> None:
    with pytest.raises(InvalidArgument, match="target"):
        TrialBatch(trials.placement, trials.start_q, trials.target[:, :2])
    with pytest.raises(InvalidArgument, match="integers"):
        TrialBatch(trials.placement.astype(float), trials.start_q, trials.target)
    assert len(TrialBatch.concatenate([trials, trials])) == 2 * len(trials)
    assert np.array_equal(trials.take(np.arange(len(trials)) < 3).placement, trials.placement[:3])
    with pytest.raises(ValueError):
        trials.start_q[0, 0] = 1.0  # read-only
    with pytest.raises(UnknownName, match="batched"):
        make_backend("gpu")


def test_decoded_sane_networks_run(
    robot: ok.Oscar6, trials: TrialBatch, batched: BatchedBackend
) -> None:
    rng = np.random.default_rng(8)
    labels = rng.integers(0, 16, size=(5, 16, 12))
    weights = rng.normal(0, 2, size=(5, 16, 12))
    w_in, w_out = decode_neurons(labels, weights)
    result = batched.run(w_in, w_out, trials.take(slice(0, 5)), mode="full_arm", step_limit_deg=5.0)
    assert np.all(np.isfinite(result.score)) and np.all(result.score <= 1.0)


# ---------------------------------------------------------------------------- MuJoCo and bench
def test_mujoco_reference_model(robot: ok.Oscar6, rng: np.random.Generator) -> None:
    pytest.importorskip("mujoco")
    from oscar_kit.bench.mujoco_reference import MujocoReference
    from oscar_kit.bench.workloads import single_scene_batch

    for mode in ok.MODES:
        reference = MujocoReference(robot, mode=mode)
        for q in rng.uniform(robot.lower, robot.upper, size=(20, robot.nq)):
            assert np.allclose(reference.hand_position(q), robot.hand_position(q), atol=1e-12)
        batch = single_scene_batch(robot, 30)
        w_in, w_out = moving_networks(np.random.default_rng(2), 30)
        mine = BatchedBackend(robot).run(w_in, w_out, batch, mode=mode, step_limit_deg=5.0)
        theirs = reference.run(w_in, w_out, batch)
        # A different narrow phase: most, not all, trials agree.
        assert np.mean(mine.outcome == theirs.outcome) > 0.8


def test_bench_report(capsys: pytest.CaptureFixture[str]) -> None:
    from oscar_kit.bench import rollout as bench

    report = bench.run_bench(n_trials=6, serial_trials=3, repeats=1, mujoco=False, pin_cpu=False)
    assert set(report["modes"]) == set(ok.MODES)
    for entry in report["modes"].values():
        assert entry["batched_equals_serial"]
        assert entry["moves_per_s"]["batched"] > 0 and entry["moves_per_s"]["serial"] > 0
    assert "serial" in bench.format_table(report)
    assert (
        bench.main(
            [
                "--json",
                "--trials",
                "4",
                "--serial-trials",
                "2",
                "--repeats",
                "1",
                "--mode",
                "hand",
                "--no-mujoco",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 1 and json.loads(printed[0])["unit"] == "arm_moves_per_s"


def _custom_scenes() -> list[ok.Scene]:
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.12).apply_translation(
        (0.55, 0.25, 0.45)
    )
    return [
        ok.Scene(
            [
                ok.box((0.6, -0.3, 0.35), (0.2, 0.3, 0.25), yaw=0.4, name="a"),
                ok.box((0.45, 0.35, 0.2), (0.15, 0.15, 0.4), name="b"),
            ]
        ),
        ok.Scene([sphere, ok.box((0.7, -0.2, 0.3), (0.2, 0.2, 0.2), name="c")]),
        ok.Scene([ok.box((0.5, 0.0, 0.5), (0.3, 0.3, 0.3), name="d")], floor=False),
    ]


@pytest.mark.parametrize("mode", ok.MODES)
def test_custom_scenes_equal_serial(robot: ok.Oscar6, mode: str) -> None:
    """Several boxes, a mesh obstacle (the serial fallbacks) and no floor."""
    scenes = _custom_scenes()
    batch = scene_trials(robot, scenes, np.random.default_rng(31), n_targets=25)
    w_in, w_out = moving_networks(np.random.default_rng(32), len(batch))
    kwargs = {"mode": mode, "step_limit_deg": 5.0, "max_moves": 15}
    want = SerialBackend(robot, scenes).run(w_in, w_out, batch, **kwargs)
    got = BatchedBackend(robot, scenes).run(w_in, w_out, batch, **kwargs)
    assert_identical(got, want)
    assert want.counts()["collision"] > 0


def test_move_bounds_hold(robot: ok.Oscar6, rng: np.random.Generator) -> None:
    """No point of a body travels farther than the bound the broad phase inflates it by."""
    from oscar_kit.world.motion import MoveChecker

    scene = ok.paper_scene(0)
    contacts = BatchContacts(robot, [scene], "full_arm")
    mover = MoveChecker(contacts)
    n, steps = 200, 64
    q0 = rng.uniform(robot.lower, robot.upper, size=(n, robot.nq))
    dq = np.zeros_like(q0)
    dq[:, :3] = rng.uniform(-1.0, 1.0, size=(n, 3)) * math.radians(5.0)
    delta = np.abs(dq[:, :3]) @ mover.rho
    delta_pair = np.abs(dq[:, :3]) @ mover.rho_pair
    # Points on each body: on the rims of its cylinder's ends and middle (on the hand sphere).
    offsets = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]])
    path = np.zeros((n, contacts.n_bodies))
    rel = np.zeros((n, len(contacts.self_pairs)))
    previous = None
    for s in np.linspace(0.0, 1.0, steps + 1):
        poses = contacts.body_poses(q0 + s * dq)
        pts = []
        for end in (-1.0, 0.0, 1.0):
            c = poses.translation + end * poses.half_axis
            local = offsets * contacts.capsule_radius[:, None, None]  # (bodies, 4, 3)
            pts.append(c[:, :, None, :] + np.einsum("nbij,bkj->nbki", poses.rotation, local))
        p = np.concatenate(pts, axis=2)  # (n, bodies, 12, 3)
        if previous is not None:
            step = np.linalg.norm(p - previous, axis=-1)
            path += step.max(axis=2)
            for k, (a, b) in enumerate(contacts.self_pairs):
                # Displacement of b's points in a's frame approximated by the change of the
                # distance between every point pair, bounded by the relative motion.
                da = np.linalg.norm(p[:, a, :, None] - p[:, b, None, :], axis=-1)
                db = np.linalg.norm(previous[:, a, :, None] - previous[:, b, None, :], axis=-1)
                rel[:, k] += np.abs(da - db).max(axis=(1, 2))
        previous = p
    assert np.all(path <= delta + 1e-9)
    assert np.all(rel <= delta_pair + 1e-9)
    assert path.max() > 0.5 * delta.max()  # the bound is not vacuous


def test_short_axis_reductions(rng: np.random.Generator) -> None:
    from oscar_kit.world import arrays

    a = rng.normal(size=(50, 4, 3))
    assert np.array_equal(arrays.max3(a), a.max(axis=-1))
    assert np.array_equal(arrays.min3(a), a.min(axis=-1))
    assert np.array_equal(arrays.any3(a > 1), (a > 1).any(axis=-1))
    assert np.allclose(arrays.sum_sq3(a), (a * a).sum(axis=-1))
    b = rng.random((30, 8, 2)) < 0.05
    assert np.array_equal(arrays.any_rows(b), b.any(axis=(1, 2)))
    assert np.array_equal(arrays.all_rows(b[:, :, 0]), b[:, :, 0].all(axis=1))
    assert arrays.any_rows(np.zeros((0, 3), bool)).shape == (0,)
    assert arrays.some(b) == bool(b.any())


# ---------------------------------------------------------------------------- joint-limit rule
@pytest.mark.parametrize("mode", ok.MODES)
def test_saturating_limits_batched_equals_serial(
    robot: ok.Oscar6, trials: TrialBatch, serial: SerialBackend, batched: BatchedBackend, mode: str
) -> None:
    """The default rule: joints stop at their limits; batched and serial agree to the bit."""
    m = 300 if mode == "hand" else 120
    w_in, w_out = moving_networks(np.random.default_rng(21), m)
    sub = trials.take(slice(0, m))
    kwargs = {"mode": mode, "step_limit_deg": 5.0, "max_moves": 40 if mode == "hand" else 15}
    ending = batched.run(w_in, w_out, sub, joint_limits="end", **kwargs)
    want = serial.run(w_in, w_out, sub, joint_limits="saturate", **kwargs)
    got = batched.run(w_in, w_out, sub, joint_limits="saturate", **kwargs)
    assert_identical(got, want)
    ctrl = list(robot.controlled)
    at_limit = np.isclose(got.final_q[:, ctrl], robot.lower[ctrl]) | np.isclose(
        got.final_q[:, ctrl], robot.upper[ctrl]
    )
    assert at_limit.any()  # some trials ran into a limit and went on
    assert np.all(got.final_q[:, ctrl] >= robot.lower[ctrl])
    assert np.all(got.final_q[:, ctrl] <= robot.upper[ctrl])
    # Under the strict "end" rule the same networks end trials at the limits, so more are illegal.
    illegal = OUTCOMES.index("illegal")
    assert np.sum(ending.outcome == illegal) > np.sum(got.outcome == illegal)
    with pytest.raises(UnknownName, match="valid joint-limit rules are: 'end', 'saturate'"):
        batched.run(w_in, w_out, sub, joint_limits="clamp", **kwargs)


def test_saturating_limits_in_the_task(robot: ok.Oscar6) -> None:
    task = ok.ReachTask(robot, ok.Scene([], floor=True), joint_limits="saturate")
    q = robot.full_q([0.0, 0.3, robot.upper[2] - 0.01])
    moved = task.apply(q, np.radians([2.0, 0.0, 5.0]))
    assert moved[2] == robot.upper[2] and moved[0] == pytest.approx(np.radians(2.0))
    assert ok.ReachTask(robot, ok.Scene([], floor=True)).joint_limits == "saturate"
    ending = ok.ReachTask(robot, ok.Scene([], floor=True), joint_limits="end")
    assert ending.apply(q, np.radians([2.0, 0.0, 5.0]))[2] > robot.upper[2]
    assert ending.check_move(q, ending.apply(q, np.radians([0, 0, 5.0])))[0] == "illegal"
    with pytest.raises(UnknownName, match="joint-limit rule"):
        ok.ReachTask(robot, ok.Scene([]), joint_limits="soft")  # type: ignore[arg-type]


def test_bench_sections_report_their_shape() -> None:
    """The optional bench sections run and report what the docs read (not a timing test)."""
    from oscar_kit.bench.rollout import batch_scaling, vector_env_rates

    scaling = batch_scaling(sizes=(1, 3), repeats=1)
    assert set(scaling["moves_per_s"]) == {"1", "3"}
    assert all(v > 0 for row in scaling["moves_per_s"].values() for v in row.values())
    vec = vector_env_rates(sizes=(2,), steps=2)
    row = vec["steps_per_s"]["2"]
    assert row["native"] > 0 and row["sync"] > 0 and row["native_over_sync"] > 0
