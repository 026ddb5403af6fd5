"""CollisionChecker against independent closed-form geometry (no FCL in the references).

Reference per link: the hand sphere is exact (point-box distance <= r). A cylinder of radius r
and length l is sandwiched between two capsules with the same radius: the capsule on the full
axis segment contains it, the capsule on the axis shortened by r at both ends lies inside it.
So "outer capsule misses" means no collision and "inner capsule hits" means collision; a pair
between the two (the end-cap band, at most r from the cylinder's ends) is not judged and is
counted instead. Floor contact is checked against the lowest vertex of yourdfpy's collision
meshes, whose vertices lie on the true surface (band: the polygon's sagitta).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
import yourdfpy

import oscar_kit as ok
from oscar_kit.errors import UnknownMode, URDFError

from .conftest import random_configurations
from .reference import (
    cylinder_points_inside,
    cylinder_surface_points,
    obb_overlap,
    point_box_distance,
    segment_box_distance,
    segment_segment_distance,
)

BOUNDARY_EPS = 1e-9  # pairs this close to touching are not judged (FP tie)


def _segments(robot: ok.Oscar6, configs: np.ndarray) -> tuple[list[str], dict[str, np.ndarray]]:
    """Per config and link: the outer and inner capsule of its collision shape.

    Returns the link names and arrays of shape (n, links, ...): ``a``, ``b`` (outer axis end
    points), ``r`` (radius), ``ia``, ``ib``, ``ir`` (inner capsule: the axis shortened by
    rho = min(r, h) at each end with radius rho, which lies inside the cylinder).
    """
    shapes = robot.collision_shapes
    links = [s.link for s in shapes]
    n, m = len(configs), len(shapes)
    out = {k: np.zeros((n, m, 3)) for k in ("a", "b", "ia", "ib")}
    out["r"] = np.zeros((n, m))
    out["ir"] = np.zeros((n, m))
    for i, q in enumerate(configs):
        poses = robot.link_transforms(q)
        for j, shape in enumerate(shapes):
            world = poses[shape.link] @ shape.origin
            c = world[:3, 3]
            if shape.kind == "cylinder":
                r, h = shape.size[0], 0.5 * shape.size[1]
                u = world[:3, 2]
                rho = min(r, h)
                out["a"][i, j], out["b"][i, j] = c - h * u, c + h * u
                out["ia"][i, j], out["ib"][i, j] = c - (h - rho) * u, c + (h - rho) * u
                out["r"][i, j], out["ir"][i, j] = r, rho
            else:  # sphere
                for key in ("a", "b", "ia", "ib"):
                    out[key][i, j] = c
                out["r"][i, j] = out["ir"][i, j] = shape.size[0]
    return links, out


def _box_distances(segs: dict[str, np.ndarray], box: ok.Obstacle, inner: bool) -> np.ndarray:
    a, b = (segs["ia"], segs["ib"]) if inner else (segs["a"], segs["b"])
    shape = a.shape[:2]
    d = segment_box_distance(a.reshape(-1, 3), b.reshape(-1, 3), box.pose, box.extents)
    return d.reshape(shape)


def _near_obstacle_configs(robot, obstacle, rng, n):
    """Seeded configurations where some link's axis passes within 0.15 m of the box (the base
    turned to within 45 deg of the box's azimuth, where nearly all of them lie)."""
    out = np.zeros((0, robot.nq))
    azimuth = math.atan2(obstacle.pose[1, 3], obstacle.pose[0, 3])
    while len(out) < n:
        batch = random_configurations(robot, rng, 4 * n)
        batch[: len(batch) // 2, 3:] = 0.0  # half with the wrist still, as in the task
        turn = rng.uniform(azimuth - math.pi / 4, azimuth + math.pi / 4, len(batch))
        batch[:, 0] = np.clip(turn, robot.lower[0], robot.upper[0])
        _, segs = _segments(robot, batch)
        near = _box_distances(segs, obstacle, inner=False).min(axis=1) < 0.15
        out = np.concatenate([out, batch[near]])
    return out[:n]


@pytest.mark.parametrize("placement", [2, 9])
def test_obstacle_contacts_match_analytic_reference(robot, rng, placement) -> None:
    scene = ok.paper_scene(placement)
    obstacle = scene.obstacles[0]
    configs = _near_obstacle_configs(robot, obstacle, rng, 1000)
    full = ok.CollisionChecker(robot, scene, mode="full_arm")
    hand = ok.CollisionChecker(robot, scene, mode="hand")
    links, segs = _segments(robot, configs)
    d_outer = _box_distances(segs, obstacle, inner=False)
    d_inner = _box_distances(segs, obstacle, inner=True)
    judged = unjudged = hits = 0
    for i, q in enumerate(configs):
        touched = {c.body for c in full.check(q).contacts if c.kind == "obstacle"}
        for k, link in enumerate(links):
            if d_outer[i, k] > segs["r"][i, k] + BOUNDARY_EPS:
                assert link not in touched, (q, link, d_outer[i, k])
                judged += 1
            elif d_inner[i, k] < segs["ir"][i, k] - BOUNDARY_EPS:
                assert link in touched, (q, link, d_inner[i, k])
                judged += 1
                hits += 1
            else:
                unjudged += 1
        # Hand mode: the hand sphere alone, exact.
        hand_pos = robot.hand_position(q)
        d_hand = float(point_box_distance(hand_pos, obstacle.pose, obstacle.extents))
        if abs(d_hand - 0.05) > BOUNDARY_EPS and abs(hand_pos[2] - 0.05) > BOUNDARY_EPS:
            expect = d_hand < 0.05 or hand_pos[2] < 0.05
            assert hand.in_collision(q) == expect, (q, d_hand)
            assert hand.check(q).obstacle == (d_hand < 0.05)
    # The end-cap band is a small part of the sample, and real hits are present.
    assert unjudged < 0.05 * (judged + unjudged)
    assert hits > 100


def test_floor_matches_yourdfpy_collision_meshes(robot, rng) -> None:
    urdf = yourdfpy.URDF.load(
        str(robot.urdf_path), build_collision_scene_graph=True, load_collision_meshes=True
    )
    scene = ok.Scene([], floor=True)
    checker = ok.CollisionChecker(robot, scene, mode="full_arm", self_collision=False)
    hand_checker = ok.CollisionChecker(robot, scene, mode="hand")
    sagitta = max(s.size[0] for s in robot.collision_shapes) * (1 - np.cos(np.pi / 32))
    configs = random_configurations(robot, rng, 2000)
    below_seen = 0
    for q in configs:
        urdf.update_cfg(dict(zip(robot.joint_names, q, strict=True)))
        lowest = {}
        cs = urdf.collision_scene
        for node in cs.graph.nodes_geometry:
            transform, geom = cs.graph[node]
            verts = trimesh.transform_points(cs.geometry[geom].vertices, transform)
            link = cs.graph.transforms.parents[node]
            lowest[link] = min(lowest.get(link, np.inf), float(verts[:, 2].min()))
        floor_links = {c.body for c in checker.check(q).contacts if c.kind == "floor"}
        for link, z in lowest.items():
            if link == "base_link":
                assert link not in floor_links
                continue
            if z < -BOUNDARY_EPS:  # a surface point is below the floor
                assert link in floor_links, (q, link, z)
                below_seen += 1
            elif z > sagitta:
                assert link not in floor_links, (q, link, z)
        hand_below = robot.hand_position(q)[2] < 0.05
        assert hand_checker.check(q).floor == hand_below
    assert below_seen > 50


def test_self_collision_matches_closed_form_reference(robot, rng) -> None:
    """Self pairs: disjoint if any bounding volume of one (capsule, box) misses one of the other;
    touching if a surface sample of one cylinder lies inside the other."""
    checker = ok.CollisionChecker(robot, ok.Scene([], floor=False), mode="full_arm")
    configs = random_configurations(robot, rng, 2000)
    links, segs = _segments(robot, configs)
    shapes = robot.collision_shapes
    assert [b.link for b in checker.bodies] == links
    poses = np.array(
        [[robot.link_transforms(q)[s.link] @ s.origin for s in shapes] for q in configs]
    )
    radius = np.array([s.size[0] for s in shapes])
    half = np.array([0.5 * s.size[1] if s.kind == "cylinder" else s.size[0] for s in shapes])
    pairs = checker.self_pairs
    ii = np.array([p[0] for p in pairs])
    jj = np.array([p[1] for p in pairs])
    n, m = len(configs), len(pairs)

    def flat(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
        return x[:, idx].reshape(-1, *x.shape[2:])

    a0, a1, b0, b1 = (
        flat(segs["a"], ii),
        flat(segs["b"], ii),
        flat(segs["a"], jj),
        flat(segs["b"], jj),
    )
    ra, rb = np.tile(radius[ii], n), np.tile(radius[jj], n)
    ha, hb = np.tile(half[ii], n), np.tile(half[jj], n)
    pa, pb = flat(poses, ii), flat(poses, jj)
    ext_a, ext_b = np.stack([ra, ra, ha], 1), np.stack([rb, rb, hb], 1)
    capsules_miss = segment_segment_distance(a0, a1, b0, b1) > ra + rb + BOUNDARY_EPS
    boxes_miss = ~obb_overlap(
        pa[:, :3, 3], pa[:, :3, :3], ext_a, pb[:, :3, 3], pb[:, :3, :3], ext_b
    )
    cap_box = _capsule_box_distance(a0, a1, pb, ext_b) > ra + BOUNDARY_EPS
    box_cap = _capsule_box_distance(b0, b1, pa, ext_a) > rb + BOUNDARY_EPS
    disjoint = (capsules_miss | boxes_miss | cap_box | box_cap).reshape(n, m)
    unit = cylinder_surface_points()
    touching = (
        cylinder_points_inside(pa, ra, ha, pb, rb, hb, unit)
        | cylinder_points_inside(pb, rb, hb, pa, ra, ha, unit)
    ).reshape(n, m)
    # Pairs with the hand sphere are exact: point-to-cylinder distance against the sphere radius.
    sphere = np.array([s.kind == "sphere" for s in shapes])
    with_hand = np.tile(sphere[jj], n)
    local = np.einsum("nji,nj->ni", pa[:, :3, :3], pb[:, :3, 3] - pa[:, :3, 3])
    gap = (
        np.hypot(
            np.maximum(np.hypot(local[:, 0], local[:, 1]) - ra, 0.0),
            np.maximum(np.abs(local[:, 2]) - ha, 0.0),
        )
        - rb
    )
    disjoint = np.where(with_hand.reshape(n, m), (gap > BOUNDARY_EPS).reshape(n, m), disjoint)
    touching = np.where(with_hand.reshape(n, m), (gap < -BOUNDARY_EPS).reshape(n, m), touching)
    assert not np.any(disjoint & touching)  # the two references never contradict each other
    judged = unjudged = hits = 0
    for i, q in enumerate(configs):
        report = checker.check(q)
        assert all(c.kind == "self" for c in report.contacts)
        contacts = {(c.body, c.other) for c in report.contacts}
        for k, (a, b) in enumerate(pairs):
            pair = (links[a], links[b])
            if disjoint[i, k]:
                assert pair not in contacts, (q, pair)
                judged += 1
            elif touching[i, k]:
                assert pair in contacts, (q, pair)
                judged += 1
                hits += 1
            else:
                unjudged += 1
    assert hits > 20
    assert unjudged < 0.02 * (judged + unjudged)


def _capsule_box_distance(a, b, poses, extents):
    """Distance from segments a-b to per-row oriented boxes (poses (n,4,4), half extents (n,3))."""
    from .reference import golden_min

    def point_to_boxes(p):
        local = np.einsum("nji,nj->ni", poses[:, :3, :3], p - poses[:, :3, 3])
        excess = np.maximum(np.abs(local) - extents, 0.0)
        return np.linalg.norm(excess, axis=1)

    return golden_min(lambda s: point_to_boxes(a + s[:, None] * (b - a)), len(a))


def test_neutral_pose_is_free_and_adjacent_links_never_collide(robot) -> None:
    checker = ok.CollisionChecker(robot, ok.Scene([], floor=True), mode="full_arm")
    assert not checker.in_collision(robot.neutral())
    names = [b.link for b in checker.bodies]
    for i, j in checker.self_pairs:
        assert robot.parent_link(names[j]) != names[i] and robot.parent_link(names[i]) != names[j]
    assert ("link1", "link2") not in {(names[i], names[j]) for i, j in checker.self_pairs}


def test_which_link_hit_what(robot) -> None:
    # A 30 cm cube at azimuth -15 deg, 0.5 m from the base axis, spanning z 0.2..0.5.
    a = np.radians(-15)
    cube = ok.box([0.5 * np.cos(a), 0.5 * np.sin(a), 0.35], [0.3] * 3, yaw=a, name="box2")
    scene = ok.Scene([cube])
    checker = ok.CollisionChecker(robot, scene, mode="full_arm")
    # Upper arm horizontal at shoulder height (z = 0.6) over the box: 4 cm clear.
    q = np.radians([-15, 90, 0, 0, 0, 0])
    assert not checker.in_collision(q)
    assert checker.min_distance(q) == pytest.approx(0.04, abs=1e-6)
    assert checker.clearance(q).body == "link2"
    # Lower the upper arm by 10 deg: it now cuts through the box.
    q = np.radians([-15, 100, 0, 0, 0, 0])
    report = checker.check(q)
    assert report.obstacle and not report.floor
    assert {c.body for c in report.contacts} >= {"link2"}
    assert all(c.other == "box2" for c in report.contacts)
    assert checker.min_distance(q) < 0.0


def test_hand_min_distance_is_exact_sphere_box_distance(robot, rng) -> None:
    scene = ok.paper_scene(4)
    checker = ok.CollisionChecker(robot, scene, mode="hand")
    box = scene.obstacles[0]
    for q in random_configurations(robot, rng, 300, all_joints=False):
        p = robot.hand_position(q)
        d_box = float(point_box_distance(p, box.pose, box.extents)) - 0.05
        d_floor = p[2] - 0.05
        if d_box > 1e-6:  # outside: the separation distance, to FCL's GJK accuracy (~7e-5 m)
            assert checker.min_distance(q) == pytest.approx(min(d_box, d_floor), abs=1e-4)


def test_mesh_obstacle_is_checked_as_mesh(robot) -> None:
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    ball.apply_translation([0.0, 0.0, 1.84])
    scene = ok.Scene([ball], floor=True)
    assert scene.obstacles[0].kind == "convex"
    checker = ok.CollisionChecker(robot, scene, mode="hand")
    assert checker.in_collision(robot.neutral())
    q = np.radians([0, 30, 0, 0, 0, 0])
    assert not checker.in_collision(q)


def test_non_convex_mesh_obstacle_encloses_a_link(robot) -> None:
    # Two disjoint boxes in one mesh: a watertight, non-convex solid (kept as an FCL surface).
    def cube(center):
        return trimesh.creation.box(
            [0.3, 0.3, 0.3], trimesh.transformations.translation_matrix(center)
        )

    pair = trimesh.util.concatenate([cube([0.0, 0.0, 1.84]), cube([0.0, 0.8, 1.84])])
    scene = ok.Scene([pair], floor=True)
    assert scene.obstacles[0].kind == "mesh"
    checker = ok.CollisionChecker(robot, scene, mode="hand")
    assert checker.in_collision(robot.neutral())  # the hand sphere is wholly inside one cube
    assert checker.check(robot.neutral()).obstacle
    assert not checker.in_collision(np.radians([0, -60, 0, 0, 0, 0]))


def test_unknown_mode(robot) -> None:
    with pytest.raises(UnknownMode, match="valid modes are: 'hand', 'full_arm'"):
        ok.CollisionChecker(robot, ok.paper_scene(0), mode="arm")  # type: ignore[arg-type]


def test_hand_without_sphere_rejected(tmp_path) -> None:
    text = ok.default_urdf_path().read_text()
    sphere = (
        '<collision>\n      <origin xyz="0 0 0" rpy="0 0 0"/>\n'
        '      <geometry><sphere radius="0.05"/>'
    )
    assert sphere in text
    text = text.replace(
        sphere, sphere.replace('<sphere radius="0.05"/>', '<box size="0.1 0.1 0.1"/>')
    )
    path = tmp_path / "boxhand.urdf"
    path.write_text(text)
    robot = ok.Oscar6(path)
    with pytest.raises(URDFError, match="exactly one collision sphere"):
        ok.CollisionChecker(robot, ok.paper_scene(0))


def test_mesh_link_geometry_from_urdf(tmp_path) -> None:
    # Replace the forearm's collision cylinder by the same cylinder as an STL file.
    mesh = trimesh.creation.cylinder(radius=0.05, height=0.5, sections=64)
    mesh.export(tmp_path / "forearm.stl")
    text = ok.default_urdf_path().read_text()
    cylinder = '<geometry><cylinder radius="0.05" length="0.5"/></geometry>\n    </collision>'
    assert text.count(cylinder) == 1
    text = text.replace(
        cylinder,
        cylinder.replace(
            '<cylinder radius="0.05" length="0.5"/>', '<mesh filename="forearm.stl"/>'
        ),
    )
    path = tmp_path / "meshy.urdf"
    path.write_text(text)
    robot = ok.Oscar6(path)
    shape = next(s for s in robot.collision_shapes if s.link == "link3")
    assert shape.kind == "mesh" and shape.filename == str((tmp_path / "forearm.stl").resolve())
    scene = ok.paper_scene(2)
    meshy = ok.CollisionChecker(robot, scene, mode="full_arm")
    plain = ok.CollisionChecker(ok.Oscar6(), scene, mode="full_arm")
    rng = np.random.default_rng(5)
    agree = 0
    for q in random_configurations(robot, rng, 300, all_joints=False):
        a = {c.body for c in meshy.check(q).contacts if c.body == "link3"}
        b = {c.body for c in plain.check(q).contacts if c.body == "link3"}
        agree += a == b
    assert agree >= 297  # the 64-gon differs from the cylinder only within its sagitta
    # Floor contact with a mesh link: forearm pointing down from a low elbow.
    q = np.radians([0, 110, 150, 0, 0, 0])
    assert {c.body for c in meshy.check(q).contacts if c.kind == "floor"} == {
        c.body for c in plain.check(q).contacts if c.kind == "floor"
    }
