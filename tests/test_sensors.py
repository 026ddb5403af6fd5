"""Proximity sensors: closed-form cases, trimesh's triangle ray casting, and through the arm
yourdfpy kinematics with face-by-face ray casting (tests/reference.py) as references."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import oscar_kit as ok
from oscar_kit.errors import InvalidArgument
from oscar_kit.sensors import SENSOR_DIRECTIONS, ProximitySensors

from .conftest import random_configurations
from .reference import UrdfKinematics, point_box_distance, sensor_readings_cm


def _trimesh_reference_cm(scene: ok.Scene, p: np.ndarray, radius: float = 0.05) -> np.ndarray:
    """First hit of each ray against the obstacles' triangles and the floor, capped at 10 cm."""
    origins = p + radius * SENSOR_DIRECTIONS
    best = np.full(6, np.inf)
    for obstacle in scene.obstacles:
        mesh = trimesh.Trimesh(obstacle.mesh.vertices, obstacle.mesh.faces)  # plain mesh copy
        locs, idx, _ = mesh.ray.intersects_location(origins, SENSOR_DIRECTIONS, multiple_hits=True)
        for loc, i in zip(locs, idx, strict=True):
            t = float(np.dot(loc - origins[i], SENSOR_DIRECTIONS[i]))
            if t >= 0:
                best[i] = min(best[i], t)
        best[mesh.contains(origins)] = 0.0
    if scene.floor:
        best[5] = min(best[5], max(origins[5, 2], 0.0))
    return np.minimum(best * 100.0, 10.0)


def test_clear_reads_exactly_ten(robot) -> None:
    checker = ok.CollisionChecker(robot, ok.paper_scene(0), mode="hand")
    reading = checker.proximity_cm(robot.neutral())  # hand 1.84 m up, far from everything
    assert reading.tolist() == [10.0] * 6
    assert reading.dtype == np.float64


def test_closed_form_box_and_floor() -> None:
    scene = ok.Scene([ok.box([0.5, 0.0, 0.35], [0.3, 0.3, 0.3])], floor=True)
    sensors = ProximitySensors(scene)
    # Hand 4 cm in front of the box's -x face (x = 0.35), at box mid-height: front sensor.
    p = np.array([0.35 - 0.05 - 0.04, 0.0, 0.35])
    np.testing.assert_allclose(sensors.read_cm(p), [10, 4, 10, 10, 10, 10], atol=1e-12)
    # Hand 3 cm above the box top (z = 0.5): below sensor.
    p = np.array([0.5, 0.0, 0.5 + 0.05 + 0.03])
    np.testing.assert_allclose(sensors.read_cm(p), [10, 10, 10, 10, 10, 3], atol=1e-12)
    # Hand 7 cm above the floor, away from the box: below sensor sees the floor.
    p = np.array([-0.5, 0.0, 0.05 + 0.07])
    np.testing.assert_allclose(sensors.read_cm(p), [10, 10, 10, 10, 10, 7], atol=1e-12)
    # Exactly at range and just beyond.
    p = np.array([-0.5, 0.0, 0.05 + 0.10])
    assert sensors.read_cm(p)[5] == 10.0
    # The sensor origin inside the box reads 0; a ray grazing a face reads its distance.
    p = np.array([0.5, 0.0, 0.5])
    assert sensors.read_cm(p)[5] == 0.0
    p = np.array([0.5, 0.15 + 0.05 + 0.02, 0.499])  # 1 mm below the top face, 2 cm to its side
    assert sensors.read_cm(p)[2] == pytest.approx(2.0, abs=1e-12)


def test_rotated_box_closed_form() -> None:
    # A 45-degree-yawed cube: its corner points at the hand along +x.
    half_diag = 0.15 * np.sqrt(2)
    scene = ok.Scene([ok.box([1.0, 0.0, 0.35], [0.3, 0.3, 0.3], yaw=np.pi / 4)], floor=False)
    p = np.array([1.0 - half_diag - 0.05 - 0.06, 0.0, 0.35])
    np.testing.assert_allclose(
        ProximitySensors(scene).read_cm(p), [10, 6, 10, 10, 10, 10], atol=1e-9
    )


@pytest.mark.parametrize("placement", range(12))
def test_matches_trimesh_ray_casting(robot, placement) -> None:
    rng = np.random.default_rng(placement)
    scene = ok.paper_scene(placement)
    checker = ok.CollisionChecker(robot, scene, mode="hand")
    box = scene.obstacles[0]
    lo, hi = box.bounds
    # Hand positions in a shell around the box, where the sensors see it.
    points = rng.uniform(lo - 0.17, hi + 0.17, size=(400, 3))
    points[:, 2] = np.maximum(points[:, 2], 0.0)
    seen = 0
    for p in points:
        ours = checker.sensors.read_cm(p)
        np.testing.assert_allclose(ours, _trimesh_reference_cm(scene, p), atol=1e-7)
        seen += int(np.any(ours < 10.0))
    assert seen > 100


@pytest.fixture(scope="module")
def urdf_fk() -> UrdfKinematics:
    return UrdfKinematics(str(ok.default_urdf_path()))


def _configurations_near(robot, box: ok.Obstacle, rng: np.random.Generator) -> np.ndarray:
    """Random arm configurations, most with the hand within sensor reach of the box or floor.

    Pinocchio's hand position only chooses the samples; the expected readings come from the
    reference kinematics of each chosen ``q``.
    """
    q = random_configurations(robot, rng, 4000)
    q[::2, 3:] = 0.0  # half with the wrist still, as in the task
    hand = np.array([robot.hand_position(x) for x in q])
    d_box = point_box_distance(hand, box.pose, box.extents)
    z = hand[:, 2]
    groups = [
        ((d_box > 0.0) & (d_box < 0.15), 60),  # near the box
        (d_box == 0.0, 3),  # centre inside the box
        ((z > 0.05) & (z < 0.15), 30),  # the below sensor within range of the floor
        (z <= 0.0, 3),  # centre below the floor
        ((d_box > 0.15) & (z > 0.15), 15),  # clear
    ]
    return np.concatenate([q[mask][:n] for mask, n in groups])


def test_proximity_through_the_arm_matches_independent_reference(robot, urdf_fk) -> None:
    # Expected: yourdfpy's forward kinematics of the hand link, then face-by-face ray casting
    # against the box and the floor (tests/reference.py); never the sensors' own code.
    assert robot.hand_frame == "hand"
    hits = np.zeros(6, dtype=int)  # per sensor: rays that see the box or floor within range
    inside = clear = 0
    for placement in range(ok.N_PAPER_PLACEMENTS):
        rng = np.random.default_rng(100 + placement)
        scene = ok.paper_scene(placement)
        checker = ok.CollisionChecker(robot, scene, mode="hand")
        assert checker.hand_radius_m == 0.05
        boxes = [(o.pose, o.extents) for o in scene.obstacles]
        for q in _configurations_near(robot, scene.obstacles[0], rng):
            hand = urdf_fk.pose(q, "hand")[:3, 3]
            want = sensor_readings_cm(hand, boxes, scene.floor, checker.hand_radius_m)
            got = checker.proximity_cm(q)
            np.testing.assert_allclose(
                got, want, rtol=0.0, atol=1e-7, err_msg=f"placement {placement}, q = {q.tolist()}"
            )
            assert np.all(got[want == 10.0] == 10.0)  # clear sensors read exactly the range
            hits += (want > 0.0) & (want < 10.0)
            inside += int(np.sum(want == 0.0))
            clear += int(np.sum(want == 10.0))
    # Every sensor sees something in range many times, and origins inside solids and clear
    # rays occur too, so the comparison is not vacuous.
    assert np.all(hits >= 20) and inside >= 100 and clear >= 1000, (hits, inside, clear)


def test_general_mesh_obstacle_matches_sphere_geometry() -> None:
    ball = trimesh.creation.icosphere(subdivisions=5, radius=0.2)
    ball.apply_translation([0.0, 0.0, 1.0])
    scene = ok.Scene([ball], floor=False)
    assert scene.obstacles[0].kind == "convex"
    sensors = ProximitySensors(scene)
    p = np.array([0.0, 0.0, 1.0 - 0.2 - 0.05 - 0.05])  # 5 cm below the ball: above sensor
    reading = sensors.read_cm(p)
    assert reading[4] == pytest.approx(5.0, abs=0.01)  # tessellation within 0.1 mm
    assert reading[[0, 1, 2, 3, 5]].tolist() == [10.0] * 5
    np.testing.assert_allclose(reading, _trimesh_reference_cm(scene, p), atol=1e-9)


def test_sensors_see_obstacles_in_both_modes(robot) -> None:
    scene = ok.paper_scene(2)
    q = np.radians([-15, 90, 0, 0, 0, 0])
    hand = ok.CollisionChecker(robot, scene, mode="hand").proximity_cm(q)
    full = ok.CollisionChecker(robot, scene, mode="full_arm").proximity_cm(q)
    np.testing.assert_array_equal(hand, full)


def test_bad_sensor_input() -> None:
    sensors = ProximitySensors(ok.paper_scene(0))
    with pytest.raises(InvalidArgument, match="3 finite numbers"):
        sensors.read_cm([0.0, np.nan, 0.0])
    with pytest.raises(InvalidArgument, match="range_m must be > 0"):
        ProximitySensors(ok.paper_scene(0), range_m=0.0)


def _near_non_boxes(scenes, rng: np.random.Generator, per_obstacle: int):
    """Hand centres around every obstacle that is not a box: on its surface's normals, from
    2 cm inside to 25 cm outside (past the 10 cm range plus the hand radius)."""
    points, index = [], []
    for s, scene in enumerate(scenes):
        for obstacle in scene.obstacles:
            if obstacle.pose is not None:
                continue
            surface, face = trimesh.sample.sample_surface(obstacle.mesh, per_obstacle, seed=s)
            away = rng.uniform(-0.02, 0.25, size=(per_obstacle, 1))
            points.append(surface + away * obstacle.mesh.face_normals[face])
            index.append(np.full(per_obstacle, s))
    return np.concatenate(points), np.concatenate(index)


def test_culled_mesh_rays_read_as_casting_every_ray(robot) -> None:
    from oscar_kit.scene_gen import load_benchmark
    from oscar_kit.world.layout import ARM_LAYOUT
    from oscar_kit.world.model import World
    from oscar_kit.world.sensors import BatchSensors

    scenes = list(load_benchmark("mixed-v1").train)[:6]
    assert sum(o.pose is None for s in scenes for o in s.obstacles) >= 4  # non-box solids
    rng = np.random.default_rng(5)
    hands, scene = _near_non_boxes(scenes, rng, 40)
    order = rng.permutation(len(scene))  # scenes interleaved, not sorted
    hands, scene = hands[order], scene[order]
    sensors = BatchSensors(scenes)
    culled = sensors.read_cm(hands, scene)
    every = np.minimum(sensors.distances_m(hands, scene) * 100.0, sensors.range_cm)
    np.testing.assert_array_equal(culled, every)
    for i in rng.choice(len(scene), 40, replace=False):  # the independent reference
        np.testing.assert_allclose(
            culled[i], _trimesh_reference_cm(scenes[scene[i]], hands[i]), atol=1e-7
        )
    seen = (culled > 0.0) & (culled < 10.0)
    assert seen.sum() >= 50 and (culled == 0.0).sum() >= 5 and (culled == 10.0).sum() >= 500
    # The same through the arm layout's rays, from arm configurations.
    world = World(robot, scenes, kernel="numpy")
    layout = world.layout_sensors(ARM_LAYOUT)
    poses = world.contacts("full_arm").body_poses(random_configurations(robot, rng, 300))
    origins, dirs = layout.rays(poses.rotation, poses.translation, poses.half_axis)
    arm_scene = rng.integers(0, len(scenes), 300)
    culled = layout.read_cm(poses.rotation, poses.translation, poses.half_axis, arm_scene)
    every = np.minimum(layout.distances_m(origins, dirs, arm_scene) * 100.0, layout.range_cm)
    np.testing.assert_array_equal(culled, every)
