"""Scenes, obstacles and the paper's placements."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

import oscar_kit as ok
from oscar_kit.errors import InvalidArgument, InvalidMesh, InvalidPlacement


def test_twelve_placements_follow_the_spec() -> None:
    placements = ok.paper_placements()
    assert len(placements) == ok.N_PAPER_PLACEMENTS == 12
    azimuths = [-75, -45, -15, 15, 45, 75]
    for p in placements:
        assert p.index == p.ring * 6 + azimuths.index(p.azimuth_deg)
        x, y, z = p.center
        assert math.hypot(x, y) == pytest.approx((0.5, 0.8)[p.ring])
        assert math.degrees(math.atan2(y, x)) == pytest.approx(p.azimuth_deg)
        assert z == 0.50 and p.size_m == 0.30  # calibrated height (docs/calibration.md)
        box = p.obstacle()
        assert box.kind == "box"
        assert box.mesh.volume == pytest.approx(0.027)
        np.testing.assert_allclose(box.bounds[:, 2], [0.35, 0.65])


def test_paper_scene() -> None:
    scene = ok.paper_scene(7)
    assert scene.floor and scene.placement == 7 and len(scene.obstacles) == 1
    assert scene.obstacles[0].name == "box7"
    assert ok.paper_scene(np.int64(3)).placement == 3


@pytest.mark.parametrize("k", [-1, 12, 2.0, "3", True, None])
def test_placement_out_of_range(k) -> None:
    with pytest.raises(InvalidPlacement, match=r"valid indices are 0\.\.11"):
        ok.paper_scene(k)


def test_plain_box_mesh_is_recognised_as_box() -> None:
    mesh = trimesh.creation.box([0.2, 0.3, 0.4])
    mesh.apply_transform(trimesh.transformations.rotation_matrix(0.3, [0, 0, 1]))
    mesh.apply_translation([1, 2, 3])
    obstacle = ok.Obstacle.from_mesh(mesh)
    assert obstacle.kind == "box"
    assert sorted(obstacle.extents) == pytest.approx([0.2, 0.3, 0.4])
    np.testing.assert_allclose(obstacle.pose[:3, 3], [1, 2, 3], atol=1e-12)


def test_empty_mesh_rejected() -> None:
    with pytest.raises(InvalidMesh, match="empty mesh"):
        ok.Scene([trimesh.Trimesh()])


def test_open_mesh_rejected() -> None:
    mesh = trimesh.creation.box([0.3, 0.3, 0.3])
    mesh.update_faces(np.arange(len(mesh.faces) - 2))
    with pytest.raises(InvalidMesh, match="not watertight"):
        ok.Scene([mesh])


def test_inside_out_mesh_rejected() -> None:
    mesh = trimesh.creation.box([0.3, 0.3, 0.3])
    mesh.invert()
    with pytest.raises(InvalidMesh, match="positive volume"):
        ok.Scene([mesh])


def test_non_mesh_rejected() -> None:
    with pytest.raises(InvalidMesh, match="must be a trimesh.Trimesh"):
        ok.Scene([np.zeros((3, 3))])  # type: ignore[list-item]


def test_box_helper_validates() -> None:
    with pytest.raises(InvalidArgument, match="positive"):
        ok.box([0, 0, 0], [0.1, -0.1, 0.1])
    with pytest.raises(InvalidArgument, match="center"):
        ok.box([0, 0], [0.1, 0.1, 0.1])


def test_duplicate_obstacle_names_rejected() -> None:
    a = ok.box([0, 0, 1], [0.1, 0.1, 0.1], name="a")
    with pytest.raises(InvalidArgument, match="unique"):
        ok.Scene([a, a])


def test_distances_within_a_threshold_and_the_nearest_obstacle() -> None:
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.2)
    ball.apply_translation([0.5, 0.0, 0.6])
    rod = trimesh.creation.cylinder(radius=0.05, height=0.4)
    rod.apply_translation([-0.3, 0.2, 0.4])
    scene = ok.Scene([ball, rod, ok.box([0.0, -0.5, 0.3], [0.2, 0.2, 0.2])], floor=True)
    assert [o.kind for o in scene.obstacles] == ["convex", "convex", "box"]
    rng = np.random.default_rng(3)
    points = rng.uniform([-0.8, -0.8, 0.0], [0.9, 0.6, 1.0], size=(400, 3))
    ball_obstacle = scene.obstacles[0]
    exact = ball_obstacle.distance(points)
    # The ball's closed form, to the tessellation's error.
    np.testing.assert_allclose(
        exact, np.maximum(np.linalg.norm(points - [0.5, 0.0, 0.6], axis=1) - 0.2, 0.0), atol=2e-3
    )
    for within in (0.0, 0.07, 0.3):
        near = ball_obstacle.distance(points, within)
        close = exact < within
        np.testing.assert_array_equal(near[close], exact[close])
        assert np.all(near[~close] >= within) and np.all(near <= exact + 1e-12)
        assert close.any() or within == 0.0
    assert (ball_obstacle.distance(points, 0.07) != exact).sum() >= 100  # the bound was used
    for p in points[:150]:
        assert scene.obstacle_distance(p) == min(
            float(o.distance(p[None])[0]) for o in scene.obstacles
        )
    assert ok.Scene([], floor=True).obstacle_distance([0.0, 0.0, 0.5]) == math.inf
