"""The compiled full-arm move equals the numpy world bit for bit: every outcome, refused
configuration and final configuration of the lock-step loop with numpy's forward pass
(``fused=False``), on the protocol corpus under both joint-limit rules, and move by move on
moves that graze the boxes, the floor and the arm itself; and it falls back where it must.
The default loop, whose sensors, forward passes and action rule are compiled too
(``ArmKernel.decide``), equals it to rounding, with every outcome and move count identical."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import oscar_kit as ok
from oscar_kit.bench.workloads import moving_networks, protocol_batch
from oscar_kit.errors import DependencyNotInstalled
from oscar_kit.reach.engine import Lockstep
from oscar_kit.reach.rules import CODE_COLLISION, CODE_ILLEGAL
from oscar_kit.rollout import BatchedBackend, BatchResult
from oscar_kit.world import World
from oscar_kit.world.compiled import (
    HAVE_NUMBA,
    KERNEL_CONFIRM,
    KERNEL_FALLBACK,
    RUN_MOVE,
    RUN_NONFINITE,
    RUN_STOPPED,
    ArmKernel,
    LayoutReader,
    decide_inputs,
)
from oscar_kit.world.layout import ARM_LAYOUT, LAYOUTS, PAPER_LAYOUT, SensorLayout, SensorSite
from oscar_kit.world.motion import ALLOWED, apply_moves

from .corpus import check_protocol_corpus, equal_to_rounding, scene_trials

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")

FIELDS = ("outcome", "score", "final_distance_cm", "start_distance_cm", "moves", "final_q")


def _identical(a: BatchResult, b: BatchResult) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


def _scenes() -> list[ok.Scene]:
    """The paper's scenes, two boxes (one turned) and a box without a floor."""
    return [
        *ok.paper_scenes(),
        ok.Scene(
            [
                ok.box((0.6, -0.3, 0.35), (0.2, 0.3, 0.25), yaw=0.4, name="a"),
                ok.box((0.45, 0.35, 0.2), (0.15, 0.15, 0.4), name="b"),
            ]
        ),
        ok.Scene([ok.box((0.5, 0.0, 0.5), (0.3, 0.3, 0.3), yaw=-0.7, name="d")], floor=False),
    ]


@pytest.fixture(scope="module")
def backends(robot):
    """The numpy path and the step loop on the compiled move (numpy's forward pass)."""
    numpy_path = BatchedBackend(robot, kernel="numpy")
    compiled = BatchedBackend(robot, kernel="compiled", fused=False)
    assert isinstance(compiled.world.kernel("full_arm"), ArmKernel)
    assert numpy_path.world.kernel("full_arm") is None
    return numpy_path, compiled


@pytest.fixture(scope="module")
def fused(robot):
    """The default: the compiled move with compiled decisions (``ArmKernel.decide``)."""
    backend = BatchedBackend(robot, kernel="compiled")
    assert backend.fused and isinstance(backend.world.kernel("full_arm"), ArmKernel)
    return backend


@pytest.mark.parametrize("joint_limits", ["saturate", "end"])
def test_protocol_corpus_equals_numpy(robot, backends, joint_limits: str) -> None:
    numpy_path, compiled = backends
    check_protocol_corpus(robot, numpy_path, compiled, "full_arm", joint_limits, _identical)


@pytest.mark.parametrize("joint_limits", ["saturate", "end"])
def test_compiled_decisions_equal_numpy_to_rounding(robot, backends, fused, joint_limits) -> None:
    """Every outcome and move count of the corpus, configurations within 1e-9 rad."""
    numpy_path, _ = backends

    def strict(a: BatchResult, b: BatchResult) -> np.ndarray:
        excused = equal_to_rounding(a, b)
        assert len(excused) == 0, f"trials {excused.tolist()} apart"  # none on this corpus
        return excused

    check_protocol_corpus(robot, numpy_path, fused, "full_arm", joint_limits, strict)


def test_compiled_decisions_are_the_fused_hand_loops(robot, fused, rng) -> None:
    """``ArmKernel.decide``: the paper's sensors bit for bit (``observe``), the forward pass
    summed in input order with the fused loop's logistic (replayed here in Python, bit for
    bit), within a few 1e-16 of numpy's, and ``decode_actions``' rule with its dead band."""
    import math

    from oscar_kit.controller import DEAD_BAND, decode_actions
    from oscar_kit.network import forward

    kernel = fused.world.kernel("full_arm")
    trials = protocol_batch(robot, seed=1)
    n = len(trials)
    w_in, w_out = moving_networks(np.random.default_rng(8), n)
    w_out = w_out.copy()
    w_out[::3, 6] = np.abs(w_out[::3, 6])  # some override units come on
    w_out[5::11, 0] = 0.0  # a direction unit of exactly 0 ...
    w_out[7::11, 2, :] = 0.3 * DEAD_BAND / 16  # ... and one inside the dead band
    hand, camera = kernel.poses(trials.start_q)
    rows = rng.permutation(n)[: n // 2]  # running rows, in any order
    scene = np.asarray(trials.placement, dtype=np.int64)
    target = np.asarray(trials.target)
    status, out, dq = kernel.decide(
        rows, hand[rows], camera[rows], target, scene, w_in, w_out, 0.05
    )
    offset, sensors = kernel.observe(hand[rows], camera[rows], target[rows], scene[rows])
    x = np.concatenate([offset, sensors], axis=1)

    def logistic(v: float) -> float:
        return 0.5 * (1.0 + (1.0 - 2.0 / (math.exp(v) + 1.0)))

    for r, t in enumerate(rows.tolist()):
        hid = []
        for h in range(16):
            acc = w_in[t, h, 0] * x[r, 0]
            for i in range(1, 9):
                acc = acc + w_in[t, h, i] * x[r, i]
            hid.append(logistic(acc))
        want = []
        for o in range(7):
            acc = w_out[t, o, 0] * hid[0]
            for h in range(1, 16):
                acc = acc + w_out[t, o, h] * hid[h]
            want.append(logistic(acc) if o in (1, 3, 5) else acc)
        assert out[r].tolist() == want, r
    np.testing.assert_allclose(out, forward(w_in[rows], w_out[rows], x), rtol=0, atol=1e-13)
    stop, steps = decode_actions(out, 0.05)
    np.testing.assert_array_equal(status == RUN_STOPPED, stop)
    assert set(status.tolist()) == {RUN_MOVE, RUN_STOPPED}
    np.testing.assert_array_equal(dq[~stop], steps[~stop])
    np.testing.assert_array_equal(dq[stop], 0.0)
    assert np.any(steps[~stop] == 0.0)  # the band and the exact zero turn no joint
    # Inputs given (other layouts): the same decisions.
    again = decide_inputs(rows, x, w_in, w_out, 0.05)
    for a, b in zip(again, (status, out, dq), strict=True):
        np.testing.assert_array_equal(a, b)
    w_out[rows[3], 0, :] = np.inf
    assert decide_inputs(rows, x, w_in, w_out, 0.05)[0][3] == RUN_NONFINITE


def test_compiled_decisions_stop_on_non_finite_outputs(robot, backends, fused) -> None:
    numpy_path, _ = backends
    trials = protocol_batch(robot, seed=0).take(np.arange(6))
    w_in, w_out = moving_networks(np.random.default_rng(1), len(trials))
    w_out = w_out.copy()
    w_out[4, 0, :] = 1e308  # finite weights whose sum overflows
    for backend in (fused, numpy_path):
        with pytest.raises(ok.OscarError, match="trial 4: network outputs must be finite"):
            backend.run(w_in, w_out, trials, mode="full_arm")


def test_batches_of_one_and_other_scenes(robot) -> None:
    scenes = _scenes()
    numpy_path = BatchedBackend(robot, scenes, kernel="numpy")
    compiled = BatchedBackend(robot, scenes, kernel="compiled", fused=False)
    fused = BatchedBackend(robot, scenes, kernel="compiled")
    batch = scene_trials(robot, scenes, np.random.default_rng(41), which=(12, 13))
    w_in, w_out = moving_networks(np.random.default_rng(42), len(batch))
    want = numpy_path.run(w_in, w_out, batch, mode="full_arm", step_limit_deg=5.0)
    _identical(compiled.run(w_in, w_out, batch, mode="full_arm", step_limit_deg=5.0), want)
    quick = fused.run(w_in, w_out, batch, mode="full_arm", step_limit_deg=5.0)
    assert len(equal_to_rounding(quick, want)) == 0
    assert want.counts()["collision"] > 5
    for i in range(0, len(batch), 9):
        one = batch.take([i])
        got = compiled.run(w_in[i], w_out[i], one, mode="full_arm", step_limit_deg=5.0)
        _identical(got, want.take([i]))
        # A trial's result does not depend on its batch.
        _identical(
            fused.run(w_in[i], w_out[i], one, mode="full_arm", step_limit_deg=5.0), quick.take([i])
        )


def test_sensor_layouts_other_than_the_papers(robot, backends, fused) -> None:
    """The arm layout and noisy paper sensors: numpy reads them, the kernel moves the arm
    (and, by default, decides: to rounding)."""
    numpy_path, compiled = backends
    trials = protocol_batch(robot, seed=0).take(np.arange(120))
    rng = np.random.default_rng(3)
    labels = rng.integers(0, 24, size=(120, 16, 12))
    weights = rng.normal(0, 2, size=(120, 16, 12))
    w_in, w_out = ok.network.decode_neurons(labels, weights, ARM_LAYOUT.n_inputs)
    for joint_limits in ("saturate", "end"):
        rules = ok.ReachRules(mode="full_arm", sensors="arm", joint_limits=joint_limits)
        want = numpy_path.run(w_in, w_out, trials, rules)
        _identical(compiled.run(w_in, w_out, trials, rules), want)
        assert len(equal_to_rounding(fused.run(w_in, w_out, trials, rules), want)) == 0
    noisy = PAPER_LAYOUT.replace(noise_cm=2.0, dropout=0.1, seed=4)
    w_in, w_out = moving_networks(np.random.default_rng(5), 120)
    rules = ok.ReachRules(mode="full_arm", sensors=noisy)
    want = numpy_path.run(w_in, w_out, trials, rules)
    assert want.counts()["collision"] > 0
    _identical(compiled.run(w_in, w_out, trials, rules), want)
    assert len(equal_to_rounding(fused.run(w_in, w_out, trials, rules), want)) == 0
    returns = rules.replace(sensors=noisy.replace(noise_when_clear=False))
    only = numpy_path.run(w_in, w_out, trials, returns)
    assert not np.array_equal(only.final_q, want.final_q)
    _identical(compiled.run(w_in, w_out, trials, returns), only)
    assert len(equal_to_rounding(fused.run(w_in, w_out, trials, returns), only)) == 0
    world = compiled.world
    ls = Lockstep(world, rules, trials.start_q[:3], trials.target[:3], trials.placement[:3])
    assert isinstance(ls.kernel, ArmKernel)
    # Both layouts were read compiled.
    for layout in (ARM_LAYOUT, noisy):
        assert isinstance(ls.kernel.layout_reader(layout), LayoutReader)


def test_layouts_fall_back_to_numpy_reading(robot, monkeypatch) -> None:
    """A numpy build that sums otherwise: no compiled reader, numpy reads, the same result."""
    monkeypatch.setattr(LayoutReader, "matches_numpy", lambda self: False)
    backend = BatchedBackend(robot, kernel="compiled", fused=False)
    kernel = backend.world.kernel("full_arm")
    assert isinstance(kernel, ArmKernel) and kernel.layout_reader(ARM_LAYOUT) is None
    trials = protocol_batch(robot, seed=2).take(np.arange(40))
    rng = np.random.default_rng(6)
    labels = rng.integers(0, 24, size=(40, 16, 12))
    w_in, w_out = ok.network.decode_neurons(labels, rng.normal(0, 2, size=(40, 16, 12)), 17)
    rules = ok.ReachRules(mode="full_arm", sensors="arm")
    want = BatchedBackend(robot, kernel="numpy").run(w_in, w_out, trials, rules)
    _identical(backend.run(w_in, w_out, trials, rules), want)


def test_layout_reader_equals_layout_sensors(robot) -> None:
    """The compiled reader of every shipped layout and of one with turned, slanted sensors on
    the upper arm, bit for bit, at configurations a hair's breadth from contact (so that many
    rays see a box or the floor) and random ones, in the paper's and other scenes."""
    world = World(robot, _scenes(), kernel="compiled")
    kernel = world.kernel("full_arm")
    assert isinstance(kernel, ArmKernel)
    rng = np.random.default_rng(13)
    q_near, _, scene_near, _ = _boundary_moves(robot, world, rng)
    q_far = rng.uniform(robot.lower, robot.upper, size=(3000, robot.nq))
    q = np.concatenate([q_near, q_far])
    scene = np.concatenate([scene_near, rng.integers(0, len(world.scenes), size=len(q_far))])
    slant = (0.6, 0.0, 0.8)
    odd = SensorLayout(
        "odd",
        (
            SensorSite("upper", "link2", -0.4, (slant, (0.0, -0.6, -0.8), (1.0, 0.0, 0.0)), "body"),
            SensorSite("elbow", "link3", -1.0, ((0.0, 0.0, -1.0), slant), "world"),
            SensorSite("hand", "hand", 0.0, ((0.36, 0.48, 0.8),), "body"),
        ),
        range_m=0.3,
    )
    poses = world.contacts("full_arm").body_poses(q)
    for layout in (*LAYOUTS.values(), odd):
        reader = kernel.layout_reader(layout)
        assert isinstance(reader, LayoutReader), layout.name
        want = world.layout_sensors(layout).read_cm(
            poses.rotation, poses.translation, poses.half_axis, scene
        )
        np.testing.assert_array_equal(reader.read_cm(q, scene), want, err_msg=layout.name)
        seen = want < layout.range_cm
        assert seen.sum() > 3000 and np.sum(want == 0.0) > 0, layout.name  # hits, and inside
    # The world hands the reader to both modes' lock-step loops; numpy reads where it must.
    assert world.layout_reader(ARM_LAYOUT) is kernel.layout_reader(ARM_LAYOUT)
    assert World(robot, _scenes(), kernel="numpy").layout_reader(ARM_LAYOUT) is None
    ball = ok.Scene([trimesh.creation.icosphere(radius=0.1)], floor=True)
    assert World(robot, [ball]).layout_reader(ARM_LAYOUT) is None


def test_restart_leaves_the_callers_arrays_alone(robot) -> None:
    """A lock-step batch keeps its own copies of the starts, targets and scenes: restarting a
    slot works on read-only arrays and changes none of the caller's."""
    trials = protocol_batch(robot, seed=1).take(np.arange(4))
    start_q, target, scene = (
        np.array(trials.start_q[:2]),
        np.array(trials.target[:2]),
        np.array(trials.placement[:2]),
    )
    for a in (start_q, target, scene):
        a.setflags(write=False)
    kept = start_q.copy(), target.copy(), scene.copy()
    ls = Lockstep(World(robot, ok.paper_scenes()), ok.ReachRules(), start_q, target, scene)
    ls.step(np.ones(2, dtype=bool), np.zeros((2, 3)))  # both stop: their slots are free
    ls.restart([0], trials.start_q[2:3], trials.target[2:3], trials.placement[2:3])
    np.testing.assert_array_equal(ls.start_q[0], trials.start_q[2])
    for a, b in zip((start_q, target, scene), kept, strict=True):
        np.testing.assert_array_equal(a, b)


def test_restarted_slots_equal(robot) -> None:
    """Lock-step trials restarted in ended slots (an env's reset) move as in numpy."""
    scenes = ok.paper_scenes()
    trials = protocol_batch(robot, seed=1).take(np.arange(60))
    runs = []
    for kernel in ("compiled", "numpy"):
        world = World(robot, scenes, kernel=kernel)
        rules = ok.ReachRules(mode="full_arm", step_limit_deg=5.0)
        first = np.arange(30)
        ls = Lockstep(
            world,
            rules,
            trials.start_q[first].copy(),
            trials.target[first].copy(),
            trials.placement[first].copy(),
        )
        rng = np.random.default_rng(7)
        fresh = 30
        seen = []
        for _ in range(30):
            if not ls.running:
                break
            inputs = ls.inputs()
            seen.append(inputs.sensors_cm.copy())
            dq = rng.uniform(-1.0, 1.0, size=(len(inputs), 3)) * rules.step_limit_rad
            ls.step(np.zeros(len(inputs), dtype=bool), dq)
            ended = np.setdiff1d(np.arange(30), ls.running_trials)[:2]
            if len(ended) and fresh < 60:
                new = np.arange(fresh, min(60, fresh + len(ended)))
                ended = ended[: len(new)]
                ls.restart(ended, trials.start_q[new], trials.target[new], trials.placement[new])
                fresh += len(new)
        runs.append((ls.result(), seen))
    (a, seen_a), (b, seen_b) = runs
    _identical(a, b)
    assert len(seen_a) == len(seen_b)
    for x, y in zip(seen_a, seen_b, strict=True):
        np.testing.assert_array_equal(x, y)


# ---------------------------------------------------------------- move by move, at the contacts
def _boundary_moves(
    robot: ok.Oscar6, world: World, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, int]]:
    """Moves from configurations a hair's breadth from contact: pairs (free, in contact) of
    configurations that differ in the controlled joints are bisected to the first contact
    along their line, and moves of 1e-9 rad to 5 degrees leave the free end toward the contact
    or in random directions. Returns the starts, the steps, the scenes and the contact kinds
    (floor, obstacle, self) found."""
    contacts = world.contacts("full_arm")
    ctrl = np.array(robot.controlled)
    kinds: dict[str, int] = {"floor": 0, "obstacle": 0, "self": 0}
    starts, steps, scene_of = [], [], []
    sizes = (1e-9, 1e-6, 1e-3, 0.02, np.radians(5.0))
    for s in range(len(world.scenes)):
        q = rng.uniform(robot.lower, robot.upper, size=(300, robot.nq))
        q[:200, 3:] = 0.0  # the task's wrist; the rest turned
        sc = np.full(len(q), s, dtype=np.int64)
        floor, touch = contacts.contacts(q, sc)
        free, hit = np.flatnonzero(~(floor | touch)), np.flatnonzero(floor | touch)
        pairs = []
        for f in free[:40]:
            c = q[f].copy()
            c[ctrl] = q[hit[len(pairs) % len(hit)], ctrl]
            pairs.append((q[f], c))
        lo = np.array([p[0] for p in pairs])
        hi = np.array([p[1] for p in pairs])
        inside = np.any(contacts.contacts(hi, sc[: len(hi)]), axis=0)
        lo, hi = lo[inside], hi[inside]
        for _ in range(45):  # bisection to ~1e-13 of the line
            mid = 0.5 * (lo + hi)
            f, t = contacts.contacts(mid, sc[: len(mid)])
            bad = f | t
            hi = np.where(bad[:, None], mid, hi)
            lo = np.where(bad[:, None], lo, mid)
        for i in range(len(lo)):
            report = contacts.checkers[s].check(hi[i])
            if report.contacts:
                kinds[report.contacts[0].kind] += 1
            toward = hi[i, ctrl] - lo[i, ctrl]
            norm = float(np.linalg.norm(toward))
            for size in sizes:
                starts.append(lo[i])
                steps.append(toward / norm * size if norm > 0 else toward)
                starts.append(lo[i])
                steps.append(rng.normal(size=len(ctrl)) * size)
                scene_of.append(s)
                scene_of.append(s)
    return np.array(starts), np.array(steps), np.array(scene_of, dtype=np.int64), kinds


@pytest.mark.parametrize("joint_limits", ["saturate", "end"])
def test_grazing_moves_equal_numpy(robot, joint_limits: str) -> None:
    world = World(robot, _scenes(), kernel="compiled")
    kernel = world.kernel("full_arm")
    assert isinstance(kernel, ArmKernel)
    mover = world.motion("full_arm")
    contacts = mover.contacts
    q_from, dq, scene, kinds = _boundary_moves(robot, world, np.random.default_rng(5))
    # Contacts of every kind were found and bisected.
    assert kinds["floor"] > 20 and kinds["obstacle"] > 20 and kinds["self"] > 20, kinds
    saturate = joint_limits == "saturate"
    q_to, hand, camera, code = kernel.move(q_from, dq, scene, saturate)
    ctrl = mover.controlled
    want_q = apply_moves(q_from, dq, ctrl, robot.lower[ctrl], robot.upper[ctrl], joint_limits)
    poses_from = contacts.body_poses(q_from)
    poses_to = contacts.body_poses(want_q, camera=True)
    want = mover.check(q_from, want_q, poses_from, poses_to, scene)
    np.testing.assert_array_equal(q_to, want_q)
    np.testing.assert_array_equal(code, want)
    np.testing.assert_array_equal(hand, poses_to.translation[:, contacts.hand_body()])
    np.testing.assert_array_equal(camera, poses_to.camera_rotation)
    assert np.sum(want == CODE_COLLISION) > 50 and np.sum(want == CODE_ILLEGAL) > 50
    assert np.sum(want == ALLOWED) > 50
    # python-fcl settled pairs within the margin, and cleared some (grazing, not touching).
    _, _, _, kcode, walked = kernel.walk(q_from, dq, scene, saturate)
    confirm = np.flatnonzero(kcode == KERNEL_CONFIRM)
    assert len(confirm) > 50
    assert np.sum(code[confirm] == ALLOWED) + np.sum(code[confirm] == CODE_ILLEGAL) > 5
    # The kernel's poses at the sub-step it stopped at are numpy's, bit for bit.
    n, at = walked.nsub[confirm], walked.at[confirm]
    cfg = q_from[confirm] + (q_to[confirm] - q_from[confirm]) * (at / n)[:, None]
    cfg[at == n] = q_to[confirm][at == n]
    poses = contacts.body_poses(cfg)
    np.testing.assert_array_equal(walked.rotation[confirm], poses.rotation)
    np.testing.assert_array_equal(walked.translation[confirm], poses.translation)


def test_the_numpy_walk_takes_over_a_full_stack(robot) -> None:
    world = World(robot, ok.paper_scenes(), kernel="compiled")
    kernel = world.kernel("full_arm")
    assert isinstance(kernel, ArmKernel)
    trials = protocol_batch(robot, seed=0).take(np.arange(150))
    w_in, w_out = moving_networks(np.random.default_rng(3), len(trials))
    rules = ok.ReachRules(mode="full_arm", step_limit_deg=5.0)
    want = BatchedBackend(robot, kernel="numpy").run(w_in, w_out, trials, rules)
    backend = BatchedBackend(robot, kernel="compiled", fused=False)
    small = backend.world.kernel("full_arm")
    assert isinstance(small, ArmKernel)
    small.stack_depth = 3
    q = trials.start_q
    dq = np.full((len(q), 3), np.radians(5.0))
    assert np.any(small.walk(q, dq, trials.placement, True)[3] == KERNEL_FALLBACK)
    _identical(backend.run(w_in, w_out, trials, rules), want)


def test_kernel_poses_are_numpys(robot, rng) -> None:
    world = World(robot, ok.paper_scenes(), kernel="compiled")
    kernel = world.kernel("full_arm")
    assert isinstance(kernel, ArmKernel)
    q = rng.uniform(robot.lower, robot.upper, size=(2000, robot.nq))
    q[:1000, 3:] = 0.0
    q[::7, 1] = 0.0
    hand, camera = kernel.poses(q)
    poses = world.contacts("full_arm").body_poses(q, camera=True)
    np.testing.assert_array_equal(
        hand, poses.translation[:, world.contacts("full_arm").hand_body()]
    )
    np.testing.assert_array_equal(camera, poses.camera_rotation)


def test_where_the_compiled_arm_move_does_not_apply(robot) -> None:
    ball = ok.Scene([trimesh.creation.icosphere(radius=0.1)], floor=True)
    assert World(robot, [ball]).kernel("full_arm") is None  # a mesh obstacle: numpy runs
    assert World(robot, [ok.paper_scene(0)], kernel="numpy").kernel("full_arm") is None
    with pytest.raises(DependencyNotInstalled, match="compiled full_arm move.*kernel='auto'"):
        World(robot, [ball], kernel="compiled").kernel("full_arm")
    # The compiled hand move's fused loop is per trial; the step loop of the arm move is not.
    backend = BatchedBackend(robot)
    assert not backend.per_trial_cost(ok.ReachRules(mode="full_arm"))
    assert backend.per_trial_cost(ok.ReachRules(mode="hand"))
