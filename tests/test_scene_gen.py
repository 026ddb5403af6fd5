"""Generated scenes: seeded, as valid as the paper scenes, and its benchmark regenerates."""

from __future__ import annotations

import numpy as np
import pytest

import oscar_kit as ok
from baselines import DLSController
from oscar_kit.errors import InvalidArgument, UnknownName
from oscar_kit.scene_gen import (
    MARGIN_M,
    SceneSpec,
    generate_benchmark,
    generate_scene,
    load_benchmark,
)


def test_the_shipped_benchmark_regenerates(robot) -> None:
    shipped = load_benchmark("mixed-v1")
    fresh = generate_benchmark("mixed-v1", robot)
    assert len(shipped.train) == 16 and len(shipped.test) == 8
    for a, b in zip(shipped.train + shipped.test, fresh.train + fresh.test, strict=True):
        assert a.name == b.name and len(a.obstacles) == len(b.obstacles)
        for oa, ob in zip(a.obstacles, b.obstacles, strict=True):
            np.testing.assert_array_equal(oa.mesh.faces, ob.mesh.faces)
            np.testing.assert_allclose(oa.mesh.vertices, ob.mesh.vertices, rtol=0, atol=1e-12)


def test_generated_scenes_are_valid_and_varied(robot) -> None:
    bench = load_benchmark("mixed-v1")
    kinds = set()
    targets = ok.paper_targets().test
    for scene in bench.train + bench.test:
        assert 2 <= len(scene.obstacles) <= 4
        kinds.update(o.kind for o in scene.obstacles)
        checker = ok.CollisionChecker(robot, scene, mode="full_arm")
        assert not checker.in_collision(robot.neutral())
        valid = sum(scene.obstacle_distance(t) >= MARGIN_M for t in targets)
        assert valid >= SceneSpec().min_valid_targets
    assert {"box", "convex"} <= kinds  # boxes, and cylinders / spheres / hulls as convex solids
    # Train and test scenes differ.
    names = {s.name for s in bench.train} & {s.name for s in bench.test}
    assert not names


def test_same_seed_same_scene_and_bad_specs(robot) -> None:
    a = generate_scene(np.random.default_rng(5), robot=robot)
    b = generate_scene(np.random.default_rng(5), robot=robot)
    for oa, ob in zip(a.obstacles, b.obstacles, strict=True):
        np.testing.assert_array_equal(oa.mesh.vertices, ob.mesh.vertices)
    with pytest.raises(InvalidArgument, match="min_obstacles"):
        SceneSpec(min_obstacles=3, max_obstacles=2)
    with pytest.raises(UnknownName):
        SceneSpec(kinds=("torus",))
    with pytest.raises(UnknownName, match="mixed-v1"):
        load_benchmark("nope")


def test_the_protocol_runs_on_generated_scenes(robot) -> None:
    scenes = load_benchmark("mixed-v1").test[:2]
    report = ok.evaluate(
        DLSController(robot),
        mode="full_arm",
        robot=robot,
        scenes=scenes,
        targets=ok.paper_targets().test[:10],
    )
    assert report.n_trials > 10 and {p.placement for p in report.per_placement} <= {0, 1}
    with pytest.raises(InvalidArgument, match="not both"):
        ok.evaluate(DLSController(robot), robot=robot, scenes=scenes, placements=[0])


def test_evolving_on_a_generated_benchmark(robot, tmp_path) -> None:
    """Training and validation trials in the benchmark's training scenes, the per-generation
    test and the final protocol in its held-out ones; the final report is `evaluate`'s."""
    from oscar_kit.evolution import EvolutionConfig, EvolutionRun
    from oscar_kit.evolution.trials import TrialRunner, test_trials, training_trials
    from oscar_kit.sane import SANEParams

    base = dict(
        generations=2,
        seed=3,
        mode="full_arm",
        scenes="mixed-v1",
        params=SANEParams(n_neurons=80, n_blueprints=20),
        select_on="validation",
    )
    config = EvolutionConfig(**base)
    runner = TrialRunner(robot, config.rules, scenes="mixed-v1")
    bench = load_benchmark("mixed-v1")
    n_train = len(bench.train)
    assert len(runner.scenes) == n_train + len(bench.test)
    train = training_trials(robot, config, 0, runner)
    assert train.placement.max() < n_train
    test = test_trials(robot, 3, runner)
    assert test.placement.min() >= n_train
    result = EvolutionRun(config, tmp_path / "one", robot=robot, progress=False).run()
    report = ok.evaluate(result.best, scenes=bench.test)
    assert result.final_report is not None
    mine, theirs = result.final_report.to_dict(), report.to_dict()
    for key in ("n_trials", "pct_within_10cm", "pct_collision", "mean_final_distance_cm"):
        assert mine[key] == pytest.approx(theirs[key], rel=1e-9), key
    two = EvolutionRun(
        EvolutionConfig(**base, workers=2, final_protocol=False),
        tmp_path / "two",
        robot=robot,
        progress=False,
    ).run()
    strip = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in result.history]
    assert strip == [{k: v for k, v in r.items() if k != "wall_time_s"} for r in two.history]
    with pytest.raises(ok.OscarError, match="scene set"):
        EvolutionConfig(scenes="mixed-v9")
