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
