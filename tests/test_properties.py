"""Property-based tests (Hypothesis): whatever a caller passes to the public API, the only
exceptions that come out are :class:`oscar_kit.errors.OscarError` subclasses, and a refused
file leaves the disk as it was."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import oscar_kit as ok
from oscar_kit.errors import OscarError

# Anything a caller might pass where an array of numbers is meant.
_FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
_ARRAYS = st.one_of(
    hnp.arrays(
        dtype=st.sampled_from([np.float64, np.float32, np.int64, np.bool_]),
        shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=8),
        elements=None,
    ),
    st.lists(_FLOATS, max_size=8),
    st.lists(st.lists(_FLOATS, max_size=4), max_size=4),
    st.text(max_size=8),
    st.none(),
    st.integers(),
    _FLOATS,
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)
_SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
_COUNTS: dict[str, int] = {}


def _count(name: str) -> None:
    _COUNTS[name] = _COUNTS.get(name, 0) + 1


def _only_oscar_errors(call, *args, **kwargs):
    try:
        return call(*args, **kwargs)
    except OscarError:
        return None


@pytest.fixture(scope="module")
def world():
    robot = ok.Oscar6()
    scene = ok.paper_scene(2)
    return {
        "robot": robot,
        "hand": ok.CollisionChecker(robot, scene, mode="hand"),
        "full": ok.CollisionChecker(robot, scene, mode="full_arm"),
        "task": ok.ReachTask(robot, scene, mode="hand", max_moves=3),
    }


@_SETTINGS
@given(q=_ARRAYS)
def test_robot_kinematics_take_anything(world, q) -> None:
    _count("Oscar6")
    robot = world["robot"]
    for call in (robot.hand_position, robot.hand_jacobian, robot.link_transforms, robot.full_q):
        out = _only_oscar_errors(call, q)
        if out is not None and isinstance(out, np.ndarray):
            assert np.all(np.isfinite(out))  # never a silent NaN


@_SETTINGS
@given(q=_ARRAYS)
def test_collision_checker_takes_anything(world, q) -> None:
    _count("CollisionChecker")
    for checker in (world["hand"], world["full"]):
        for call in (checker.in_collision, checker.min_distance, checker.proximity_cm):
            out = _only_oscar_errors(call, q)
            if isinstance(out, np.ndarray | float):
                assert np.all(np.isfinite(out))


@_SETTINGS
@given(start=_ARRAYS, target=_ARRAYS, action=_ARRAYS)
def test_rollout_takes_anything(world, start, target, action) -> None:
    _count("ReachTask.rollout")

    def controller(obs):
        return ok.Action(np.asarray(action) if action is not None else action)  # type: ignore[arg-type]

    _only_oscar_errors(world["task"].rollout, controller, start, target)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.one_of(st.integers(-5, 5), st.floats(), st.text(max_size=3), st.none()),
    mode=st.one_of(st.sampled_from(["hand", "full_arm", "arm", ""]), st.integers()),
    targets=st.one_of(st.none(), _ARRAYS),
    placements=st.one_of(st.none(), st.lists(st.integers(-2, 14), max_size=3), st.text(max_size=2)),
)
def test_evaluate_takes_anything(world, seed, mode, targets, placements) -> None:
    _count("evaluate")

    def stop(obs):
        return ok.Action.halt()

    report = _only_oscar_errors(
        ok.evaluate,
        stop,
        mode=mode,
        seed=seed,
        robot=world["robot"],
        targets=targets,
        placements=placements,
    )
    if report is not None:
        assert report.n_trials >= 0 and not math.isnan(report.pct_stopped or 0.0)


@pytest.fixture(scope="module")
def real_files(tmp_path_factory, world):
    """A real network, checkpoint and episode file to mutate."""
    from oscar_kit.evolution import EvolutionConfig, EvolutionRun
    from oscar_kit.sane import SANEParams
    from oscar_kit.viz.episodes import save_episode

    folder = tmp_path_factory.mktemp("real")
    net = ok.load_pretrained("primary", "hand").save(folder / "net.npz")
    EvolutionRun(
        EvolutionConfig(
            generations=1,
            params=SANEParams(n_neurons=40, n_blueprints=10),
            final_protocol=False,
        ),
        folder / "run",
        robot=world["robot"],
        progress=False,
    ).run()
    task = world["task"]
    episode = task.rollout(
        lambda obs: ok.Action.halt(),
        task.sample_start(np.random.default_rng(0)),
        ok.paper_targets().test[1],
    )
    save_episode(folder / "episode.npz", episode)
    return {
        "network": net.read_bytes(),
        "checkpoint": (folder / "run" / "checkpoint.npz").read_bytes(),
        "episode": (folder / "episode.npz").read_bytes(),
        "run": folder / "run",
    }


def _mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    out = bytearray(data)
    for pos, value in edits:
        out[pos % len(out)] = value
    return bytes(out[:cut] if cut is not None else out)


_EDITS = st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=4)
_CUTS = st.one_of(st.none(), st.integers(0, 4000))


@settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    data=st.one_of(st.binary(max_size=300), st.just(b"")),
    edits=_EDITS,
    cut=_CUTS,
    kind=st.sampled_from(["network", "episode"]),
)
def test_file_loaders_take_any_bytes(real_files, tmp_path, data, edits, cut, kind) -> None:
    from oscar_kit.viz.episodes import load_episode

    _count(f"load {kind}")
    source = real_files[kind] if edits or cut is not None else data
    path = tmp_path / f"{kind}.npz"
    path.write_bytes(_mutate(source, edits, cut) if source else source)
    loader = ok.ControllerNetwork.load if kind == "network" else load_episode
    _only_oscar_errors(loader, path)


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(edits=_EDITS, cut=_CUTS)
def test_a_refused_checkpoint_changes_nothing_on_disk(
    world, real_files, tmp_path, edits, cut
) -> None:
    from oscar_kit.evolution import EvolutionConfig, EvolutionRun
    from oscar_kit.sane import SANEParams

    _count("resume checkpoint")
    run = tmp_path / "run"
    if run.exists():
        shutil.rmtree(run)
    shutil.copytree(real_files["run"], run)
    (run / "checkpoint.npz").write_bytes(_mutate(real_files["checkpoint"], edits, cut))
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.name != ".lock"}
    config = EvolutionConfig(
        generations=1, params=SANEParams(n_neurons=40, n_blueprints=10), final_protocol=False
    )
    try:
        EvolutionRun(config, run, robot=world["robot"], progress=False).run(resume=True)
    except OscarError:
        after = {p.name: p.read_bytes() for p in run.iterdir() if p.name != ".lock"}
        assert after == before


def test_report_example_counts() -> None:
    """Runs last: how many examples each property saw (printed for the record)."""
    print("hypothesis examples:", dict(sorted(_COUNTS.items())))
    assert all(n > 0 for n in _COUNTS.values())


def test_paths_exist() -> None:
    assert Path(ok.Oscar6().urdf_path).is_file()


def test_absurdly_far_targets_are_refused_in_one_clear_error(world) -> None:
    """Found by the property test above: a target 1e154 m away overflowed the distance."""
    far = [[0.0, 0.0, 1.3407807929942597e154]]
    with pytest.raises(ok.OscarError, match="within 1000 m of the base"):
        ok.evaluate(lambda obs: ok.Action.halt(), mode="hand", targets=far, robot=world["robot"])
    with pytest.raises(ok.OscarError, match="within 1000 m of the base"):
        world["task"].rollout(lambda obs: ok.Action.halt(), world["robot"].neutral(), far[0])
