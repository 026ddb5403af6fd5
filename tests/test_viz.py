"""The meshcat viewer (``oscar_kit.viz``): drawing, animation, pages, episodes, servers, CLI.

Scene contents are checked by decoding the commands of the page meshcat builds (its
``static_html``) and comparing them with independent quantities: link poses from
``robot.link_transforms``, the episode's hand positions, the sensor model's readings. A real
headless Chromium opens the saved page and the screenshots are checked pixel by pixel; it is
skipped, with the reason, where Chromium is not installed (CI installs it). Every meshcat server
is bound to 127.0.0.1 and is stopped by the test that started it.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import dataclasses
import importlib
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import umsgpack

import oscar_kit as ok
from baselines import make_baseline
from oscar_kit.errors import (
    FileFormatError,
    InvalidArgument,
    InvalidPlacement,
    InvalidTarget,
    OscarError,
    RobotMismatch,
    UnknownName,
    ViewerError,
)
from oscar_kit.evaluation import evaluate, protocol_trials
from oscar_kit.network import N_HIDDEN, ControllerNetwork
from oscar_kit.viz import (
    ArmStyle,
    MeshcatConnection,
    MeshcatServer,
    MeshcatViewer,
    load_episode,
    load_episode_metadata,
    protocol_episode,
    resolve_color,
    running_server_pids,
    save_episode,
)
from oscar_kit.viz import cli as view_cli
from oscar_kit.viz import meshcat_viewer as mv
from oscar_kit.viz.server import pid_alive
from oscar_kit.viz.style import (
    COLORS,
    CONTACT_COLOR,
    GHOST_OPACITY,
    OBSTACLE_COLOR,
    TARGET_COLOR,
)

# A DLS trial (hand mode) that hits the box of placement 2 with the hand after 14 moves.
PLACEMENT, TARGET = 2, 47
ROOT = "/meshcat/oscar"


# ---------------------------------------------------------------------- helpers / fixtures
def _listening_addresses(pid: int) -> list[str]:
    """Local addresses (hex ``ADDR:PORT`` of /proc/net/tcp) of the process's listening sockets."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        match = re.match(r"socket:\[(\d+)\]", target)
        if match:
            inodes.add(match.group(1))
    out = []
    for table in ("tcp", "tcp6"):
        path = Path(f"/proc/{pid}/net/{table}")
        if not path.is_file():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:  # 0A = LISTEN
                out.append(fields[1])
    return out


def _assert_loopback_only(pid: int) -> None:
    addresses = _listening_addresses(pid)
    assert addresses, "the server listens on nothing"
    for address in addresses:
        host = address.split(":")[0]
        assert host in ("0100007F", "00000000000000000000000001000000"), address


def _commands(page: str) -> list[dict[str, Any]]:
    """The meshcat commands embedded in a static page, decoded."""
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', page)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def _by_path(commands: list[dict[str, Any]], kind: str) -> dict[str, dict[str, Any]]:
    return {c["path"]: c for c in commands if c["type"] == kind}


def _matrix(command: dict[str, Any]) -> np.ndarray:
    return np.array(command["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major


def _animation(commands: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """path -> {track name: (times [s], values)} of the last set_animation command."""
    anim = [c for c in commands if c["type"] == "set_animation"][-1]
    out: dict[str, dict[str, Any]] = {}
    for item in anim["animations"]:
        clip = item["clip"]
        tracks = {}
        for track in clip["tracks"]:
            times = np.array([k["time"] for k in track["keys"]], dtype=np.float64) / clip["fps"]
            tracks[track["name"]] = (times, [k["value"] for k in track["keys"]])
        out[item["path"]] = tracks
    return out


@pytest.fixture(scope="module")
def server():
    with MeshcatServer() as srv:
        assert srv.running and pid_alive(srv.pid)
        yield srv
    assert not pid_alive(srv.pid)


@pytest.fixture(scope="module")
def dls(robot):
    return make_baseline("dls", robot)


@pytest.fixture(scope="module")
def episode(robot, dls) -> ok.Episode:
    ep = protocol_episode(dls, placement=PLACEMENT, target_index=TARGET, robot=robot)
    assert ep.outcome == "collision" and ep.contacts[0].body == "hand" and ep.moves >= 8
    return ep


@pytest.fixture(scope="module")
def network() -> ControllerNetwork:
    rng = np.random.default_rng(7)
    labels = rng.integers(0, 16, size=(N_HIDDEN, 12))
    return ControllerNetwork(labels, rng.normal(0.0, 2.0, size=(N_HIDDEN, 12)))


@pytest.fixture
def viewer(robot, server):
    with MeshcatViewer(robot, zmq_url=server.zmq_url, quiet=True) as v:
        yield v
    assert server.running  # an attached viewer leaves the server alone


# ---------------------------------------------------------------------- API / style
@pytest.mark.parametrize(
    "name",
    [
        "oscar_kit.viz",
        "oscar_kit.viz.base",
        "oscar_kit.viz.cli",
        "oscar_kit.viz.episodes",
        "oscar_kit.viz.meshcat_viewer",
        "oscar_kit.viz.server",
        "oscar_kit.viz.style",
    ],
)
def test_star_import_matches_all(name: str) -> None:
    module = importlib.import_module(name)
    namespace: dict[str, object] = {}
    exec(f"from {name} import *", namespace)
    assert {k for k in namespace if k != "__builtins__"} == set(module.__all__)


def test_meshcat_viewer_implements_the_base_interface() -> None:
    from oscar_kit.viz import BaseViewer

    assert issubclass(MeshcatViewer, BaseViewer)
    assert not getattr(MeshcatViewer, "__abstractmethods__", None)
    for method in ("display", "show", "play", "save_html", "close", "set_scene"):
        assert callable(getattr(MeshcatViewer, method))


def test_colors_resolve_and_unknown_names_list_the_valid_ones() -> None:
    assert resolve_color("orange") == COLORS["orange"]
    assert resolve_color(" Teal ") == COLORS["teal"]
    assert resolve_color("#00ff7f") == 0x00FF7F
    assert resolve_color(0x123456) == 0x123456
    with pytest.raises(UnknownName, match="mauve.*'orange'.*#rrggbb") as info:
        resolve_color("mauve")
    assert isinstance(info.value, OscarError) and "teal" in info.value.valid
    for bad in (-1, 0x1000000, True, 1.5):
        with pytest.raises(InvalidArgument):
            resolve_color(bad)  # type: ignore[arg-type]
    assert ArmStyle.for_index(0) == ArmStyle(None, 1.0)
    ghost = ArmStyle.for_index(1)
    assert ghost.color == COLORS["teal"] and ghost.opacity == GHOST_OPACITY
    assert ArmStyle.for_index(2, "pink").color == COLORS["pink"]
    with pytest.raises(InvalidArgument):
        ArmStyle(None, 0.0)


def test_camera_projection_matches_a_hand_computed_pinhole() -> None:
    cam = mv.Camera((3.0, 0.0, 0.0), (0.0, 0.0, 0.0), 90.0)
    # Looking along -x with z up: +y is to the right, focal length = half the height.
    px = cam.project([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.5], [4.0, 0.0, 0.0]], 200, 100)
    np.testing.assert_allclose(px[0], [100.0, 50.0])
    np.testing.assert_allclose(px[1], [100.0 + 50.0 / 3.0, 50.0])
    np.testing.assert_allclose(px[2], [100.0, 50.0 - 25.0])
    assert np.all(np.isnan(px[3]))  # behind the camera


# ---------------------------------------------------------------------- episodes
def test_episode_round_trip(tmp_path, robot, episode) -> None:
    path = save_episode(tmp_path / "ep.npz", episode, {"label": "dls", "seed": 0})
    back = load_episode(path, robot)
    for name in ("q", "hand", "target", "blocked_q"):
        np.testing.assert_array_equal(getattr(back, name), getattr(episode, name))
    for name in ("outcome", "score", "start_distance_cm", "final_distance_cm", "mode"):
        assert getattr(back, name) == getattr(episode, name)
    assert back.placement == PLACEMENT and back.contacts == episode.contacts
    assert back.robot_name == robot.name and back.step_limit_deg == episode.step_limit_deg
    assert load_episode_metadata(path) == {"label": "dls", "seed": 0}
    with np.load(path, allow_pickle=False) as data:  # readable without pickles
        assert set(data.files) >= {"q", "hand", "target", "meta", "blocked_q"}


def test_episode_without_refusal_round_trips(tmp_path, robot, dls) -> None:
    ep = protocol_episode(dls, placement=0, target_index=0, robot=robot)
    assert ep.blocked_q is None
    back = load_episode(save_episode(tmp_path / "free.npz", ep), robot)
    assert back.blocked_q is None and back.contacts == () and back.outcome == ep.outcome


def test_episode_file_errors(tmp_path, robot, episode, network) -> None:
    with pytest.raises(FileFormatError, match="not found"):
        load_episode(tmp_path / "missing.npz")
    with pytest.raises(FileFormatError, match="is not a saved oscar_kit.Episode"):
        load_episode(network.save(tmp_path / "net.npz"))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(FileFormatError, match="not an .npz archive"):
        load_episode(tmp_path / "junk.npz")
    other = dataclasses.replace(episode, robot_name="puma560")
    path = save_episode(tmp_path / "other.npz", other)
    with pytest.raises(RobotMismatch, match="puma560") as info:
        load_episode(path, robot)
    assert info.value.expected == robot.name and info.value.got == "puma560"
    load_episode(path)  # without a robot to check against it loads
    short = dataclasses.replace(episode, q=episode.q[:, :3], blocked_q=episode.blocked_q[:3])
    with pytest.raises(RobotMismatch, match="3 joint values"):
        load_episode(save_episode(tmp_path / "short.npz", short), robot)
    with pytest.raises(InvalidArgument, match="JSON"):
        save_episode(tmp_path / "bad.npz", episode, {"x": object()})


def test_protocol_episode_is_the_evaluation_trial(robot, dls, episode) -> None:
    trials, _ = protocol_trials(robot, 0, placements=[PLACEMENT])
    report = evaluate(
        dls, mode="hand", seed=0, robot=robot, placements=[PLACEMENT], keep_episodes=True
    )
    index = [t.target_index for t in trials].index(TARGET)
    np.testing.assert_array_equal(report.episodes[index].q, episode.q)
    assert report.episodes[index].outcome == episode.outcome


def test_protocol_episode_errors(robot, dls) -> None:
    with pytest.raises(InvalidPlacement, match="0..11"):
        protocol_episode(dls, placement=12, target_index=0, robot=robot)
    with pytest.raises(InvalidTarget, match="0..49"):
        protocol_episode(dls, placement=0, target_index=50, robot=robot)
    with pytest.raises(InvalidArgument, match="valid targets for placement 1: 1, 2"):
        protocol_episode(dls, placement=1, target_index=0, robot=robot)


# ---------------------------------------------------------------------- servers
def test_server_is_loopback_only_serves_the_page_and_stops(server) -> None:
    assert server.zmq_url.startswith("tcp://127.0.0.1:")
    assert server.web_url.startswith("http://127.0.0.1:")
    _assert_loopback_only(server.pid)
    with urllib.request.urlopen(server.web_url, timeout=10) as response:
        assert response.status == 200 and b"MeshCat" in response.read()
    assert server.pid in running_server_pids()


def test_server_stop_is_idempotent_and_leaves_no_process() -> None:
    srv = MeshcatServer()
    pid = srv.pid
    assert pid_alive(pid) and pid in running_server_pids()
    log = srv._log_path
    srv.stop()
    srv.stop()
    assert not pid_alive(pid) and pid not in running_server_pids() and not srv.running
    assert not log.exists()


def test_server_exits_by_itself_when_its_parent_is_killed() -> None:
    code = (
        "import time\n"
        "from oscar_kit.viz.server import MeshcatServer\n"
        "s = MeshcatServer()\n"
        "print(s.pid, s._log_path, flush=True)\n"
        "time.sleep(120)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        pid_text, log_text = parent.stdout.readline().split(maxsplit=1)
        server_pid, log = int(pid_text), Path(log_text.strip())
        assert pid_alive(server_pid) and log.is_file()
    finally:
        os.kill(parent.pid, signal.SIGKILL)  # no atexit, no close(): only the watchdog is left
        parent.wait()
    deadline = time.monotonic() + 10.0
    while pid_alive(server_pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not pid_alive(server_pid)
    assert not log.exists()  # an orphan removes its own log: nothing is left in the temp folder


def test_connection_to_nothing_times_out_with_a_viewer_error() -> None:
    import socket

    with socket.socket() as s:  # a free loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.perf_counter()
    with pytest.raises(ViewerError, match="did not answer within 0.3 s"):
        MeshcatConnection(f"tcp://127.0.0.1:{port}", timeout_s=0.3)
    assert time.perf_counter() - start < 5.0
    with pytest.raises(InvalidArgument):
        MeshcatConnection("127.0.0.1:6000")


def test_viewer_with_its_own_server_stops_it_on_close_and_on_errors(robot, episode) -> None:
    with MeshcatViewer(robot, quiet=True) as v:
        pid = v.server_pid
        assert pid is not None and pid_alive(pid)
        _assert_loopback_only(pid)
        assert v.url.startswith("http://127.0.0.1:")
    assert not pid_alive(pid) and v.closed
    with pytest.raises(ViewerError, match="closed"):
        v.show(robot.neutral())
    v.close()  # idempotent

    other = dataclasses.replace(episode, robot_name="puma560")
    with pytest.raises(RobotMismatch), MeshcatViewer(robot, quiet=True) as v2:
        pid2 = v2.server_pid
        v2.play(other)
    assert pid2 is not None and not pid_alive(pid2) and pid2 not in running_server_pids()


def test_viewer_prints_its_url(robot, server, capsys) -> None:
    with MeshcatViewer(robot, zmq_url=server.zmq_url) as v:
        assert v.url in capsys.readouterr().out


# ---------------------------------------------------------------------- drawing
def test_show_draws_every_visual_shape_at_the_link_poses(viewer, robot, rng) -> None:
    q = rng.uniform(robot.lower, robot.upper)
    viewer.show(q)
    commands = _commands(viewer.static_html())
    objects = _by_path(commands, "set_object")
    transforms = _by_path(commands, "set_transform")
    poses = robot.link_transforms(q)
    per_link: dict[str, int] = {}
    for shape in robot.visual_shapes:
        j = per_link.setdefault(shape.link, 0)
        per_link[shape.link] += 1
        path = f"{ROOT}/arms/0/links/{shape.link}/visual/{j}"
        obj = objects[path]["object"]
        assert (
            obj["geometries"][0]["type"]
            == {
                "cylinder": "CylinderGeometry",
                "sphere": "SphereGeometry",
                "box": "BoxGeometry",
            }[shape.kind]
        )
        assert obj["materials"][0]["color"] == (
            round(shape.rgba[0] * 255) << 16
            | round(shape.rgba[1] * 255) << 8
            | round(shape.rgba[2] * 255)
        )
        local = _matrix(transforms[path])
        if shape.kind == "cylinder":  # meshcat's cylinders are along y
            np.testing.assert_allclose(local[:3, 1], shape.origin[:3, 2], atol=1e-12)
            assert obj["geometries"][0]["height"] == pytest.approx(shape.size[1])
        np.testing.assert_allclose(local[:3, 3], shape.origin[:3, 3], atol=1e-12)
    for link in per_link:
        world = _matrix(transforms[f"{ROOT}/arms/0/links/{link}"])
        np.testing.assert_allclose(world, poses[link], atol=1e-12)
    # The hand link's origin is the hand position.
    np.testing.assert_allclose(
        _matrix(transforms[f"{ROOT}/arms/0/links/hand"])[:3, 3], robot.hand_position(q), atol=1e-12
    )
    # meshcat's grid and axes are hidden, the floor is drawn.
    assert f"{ROOT}/floor/plane" in objects


def test_show_validates_q(viewer) -> None:
    with pytest.raises(ok.errors.InvalidConfiguration):
        viewer.show([0.0, 0.0])
    with pytest.raises(InvalidArgument):
        viewer.show(np.zeros(6), arm=-1)


def test_scene_obstacles_are_drawn_where_they_are(viewer) -> None:
    scene = ok.paper_scene(7)
    viewer.set_scene(scene)
    commands = _commands(viewer.static_html())
    objects = _by_path(commands, "set_object")
    transforms = _by_path(commands, "set_transform")
    (obstacle,) = scene.obstacles
    path = f"{ROOT}/obstacles/{obstacle.name}/solid"
    geometry = objects[path]["object"]["geometries"][0]
    assert geometry["type"] == "BoxGeometry"
    assert [geometry["width"], geometry["height"], geometry["depth"]] == pytest.approx([0.3] * 3)
    np.testing.assert_allclose(_matrix(transforms[path]), obstacle.pose, atol=1e-12)
    assert objects[path]["object"]["materials"][0]["color"] == OBSTACLE_COLOR


def test_mesh_obstacles_are_drawn_as_triangles(viewer) -> None:
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=1, radius=0.1)
    sphere.apply_translation([0.6, 0.0, 0.4])
    viewer.set_scene(ok.Scene([sphere]))
    objects = _by_path(_commands(viewer.static_html()), "set_object")
    geometry = objects[f"{ROOT}/obstacles/obstacle0/solid"]["object"]["geometries"][0]
    assert geometry["type"] == "BufferGeometry"


def test_mesh_visual_shapes_are_loaded_and_scaled(tmp_path) -> None:
    import trimesh

    from oscar_kit.robot import LinkShape
    from oscar_kit.viz.drawing import shape_geometry

    path = tmp_path / "part.stl"
    trimesh.creation.box(extents=[0.1, 0.2, 0.3]).export(path)
    shape = LinkShape("link2", "mesh", (2.0, 2.0, 2.0), np.eye(4), str(path))
    geometry, pose = shape_geometry(shape)
    np.testing.assert_allclose(np.ptp(geometry.vertices, axis=0), [0.2, 0.4, 0.6], atol=1e-6)
    np.testing.assert_array_equal(pose, np.eye(4))
    broken = LinkShape("link2", "mesh", (1.0, 1.0, 1.0), np.eye(4), str(tmp_path / "none.stl"))
    with pytest.raises(ok.errors.URDFError, match="cannot load mesh"):
        shape_geometry(broken)


def test_play_animates_the_link_poses_with_the_right_timing(viewer, robot, episode) -> None:
    duration = viewer.play(episode, labels=["dls"], move_duration_s=0.2, hold_s=1.0)
    n = episode.moves
    assert duration == pytest.approx((n + 1) * 0.2 + 1.0)  # + the refused move + the hold
    commands = _commands(viewer.static_html())
    anim = _animation(commands)
    times, values = anim[f"{ROOT}/arms/0/links/hand"][".position"]
    np.testing.assert_allclose(times[:-1], 0.2 * np.arange(n + 1))
    assert times[-1] == pytest.approx(duration)
    np.testing.assert_allclose(np.array(values[:-1]), episode.hand, atol=1e-12)
    np.testing.assert_allclose(values[-1], episode.hand[-1], atol=1e-12)  # holds the end
    for k in (0, n // 2, n):
        pose = robot.link_transforms(episode.q[k])["link3"]
        t, v = anim[f"{ROOT}/arms/0/links/link3"][".position"]
        np.testing.assert_allclose(v[k], pose[:3, 3], atol=1e-12)
        _, qv = anim[f"{ROOT}/arms/0/links/link3"][".quaternion"]
        x, y, z, w = qv[k]
        rot = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(rot, pose[:3, :3], atol=1e-9)
    # The trail: dot k appears when the hand gets there.
    t, v = anim[f"{ROOT}/arms/0/trail/5"][".visible"]
    assert list(v) == [False, True, True] and t[1] == pytest.approx(1.0)
    objects = _by_path(commands, "set_object")
    np.testing.assert_allclose(
        _matrix(_by_path(commands, "set_transform")[f"{ROOT}/arms/0/trail/5"])[:3, 3],
        episode.hand[5],
    )
    assert objects[f"{ROOT}/targets/0"]["object"]["materials"][0]["color"] == TARGET_COLOR


def test_a_collision_highlights_the_touching_link_and_the_blocked_pose(
    viewer, robot, episode
) -> None:
    viewer.play(episode, move_duration_s=0.25, hold_s=0.5)
    commands = _commands(viewer.static_html())
    anim = _animation(commands)
    refused_at = (episode.moves + 1) * 0.25
    for path in (
        f"{ROOT}/arms/0/links/hand/contact",
        f"{ROOT}/arms/0/blocked",
        f"{ROOT}/obstacles/box{PLACEMENT}/contact",
    ):
        times, values = anim[path][".visible"]
        assert values[0] is False and values[1] is True, path
        assert times[1] == pytest.approx(refused_at), path
    objects = _by_path(commands, "set_object")
    red = objects[f"{ROOT}/arms/0/links/hand/contact/0"]["object"]["materials"][0]
    assert red["color"] == CONTACT_COLOR
    # Only the touching link gets an overlay; the ghost stands at the blocked configuration.
    assert not any(p.startswith(f"{ROOT}/arms/0/links/link2/contact") for p in objects)
    transforms = _by_path(commands, "set_transform")
    blocked = robot.link_transforms(episode.blocked_q)["hand"]
    np.testing.assert_allclose(
        _matrix(transforms[f"{ROOT}/arms/0/blocked/links/hand"]), blocked, atol=1e-12
    )
    titles = [e.label for e in viewer.legend]
    assert "contact at the refused move" in titles and "obstacle" in titles


def test_two_episodes_share_one_animation_the_second_ghosted(viewer, robot, episode, network):
    other = protocol_episode(network, placement=PLACEMENT, target_index=TARGET, robot=robot)
    viewer.play([episode, other], labels=["dls", "net"], move_duration_s=0.1)
    commands = _commands(viewer.static_html())
    objects = _by_path(commands, "set_object")
    solid = objects[f"{ROOT}/arms/0/links/link2/visual/0"]["object"]["materials"][0]
    ghost = objects[f"{ROOT}/arms/1/links/link2/visual/0"]["object"]["materials"][0]
    assert solid["opacity"] == 1.0 and not solid["transparent"]
    assert ghost["opacity"] == pytest.approx(GHOST_OPACITY) and ghost["transparent"]
    assert ghost["color"] == COLORS["teal"]
    anim = _animation(commands)
    end0 = anim[f"{ROOT}/arms/0/links/hand"][".position"][0][-1]
    end1 = anim[f"{ROOT}/arms/1/links/hand"][".position"][0][-1]
    assert end0 == pytest.approx(end1)  # one common end, so repetitions stay in step
    assert len([c for c in commands if c["type"] == "set_object" and "/targets/" in c["path"]]) == 1
    labels = [e.label for e in viewer.legend]
    assert labels[:2] == ["dls", "net"] and viewer.legend[1].ghost
    page = viewer.static_html()
    assert 'id="oscar-legend"' in page and "dls" in page and "net" in page
    title = re.search(r"<title>(.*?)</title>", page).group(1)
    assert "dls orange" in title and "net teal" in title and "target green" in title


def test_play_with_colours_and_errors(viewer, robot, episode) -> None:
    viewer.play([episode, episode], colors=["#112233", "pink"], labels=["a", "b"])
    objects = _by_path(_commands(viewer.static_html()), "set_object")
    assert (
        objects[f"{ROOT}/arms/0/links/link2/visual/0"]["object"]["materials"][0]["color"]
        == 0x112233
    )
    with pytest.raises(UnknownName, match="mauve"):
        viewer.play(episode, colors=["mauve"])
    with pytest.raises(InvalidArgument, match="one label"):
        viewer.play([episode, episode], labels=["only one"])
    with pytest.raises(InvalidArgument, match="move_duration_s"):
        viewer.play(episode, move_duration_s=0.0)
    with pytest.raises(InvalidArgument):
        viewer.play([])
    with pytest.raises(RobotMismatch):
        viewer.play(dataclasses.replace(episode, robot_name="puma560"))
    with pytest.raises(InvalidArgument, match="placement"):
        viewer.play([episode, dataclasses.replace(episode, placement=3)])
    viewer.set_scene(ok.paper_scene(5))
    with pytest.raises(InvalidArgument, match="set_scene"):
        viewer.play(episode)


def test_episodes_without_moves_play(viewer, robot, dls) -> None:
    stopper = protocol_episode(
        lambda obs: ok.Action.halt(), placement=0, target_index=0, robot=robot
    )
    hit_at_once = protocol_episode(dls, placement=8, target_index=5, robot=robot)
    assert stopper.moves == 0 and hit_at_once.moves == 0 and hit_at_once.collided
    duration = viewer.play([stopper], move_duration_s=0.5, hold_s=1.0)
    assert duration == pytest.approx(1.0)
    viewer.set_scene(ok.paper_scene(8))
    duration = viewer.play(hit_at_once, move_duration_s=0.5, hold_s=1.0)
    assert duration == pytest.approx(1.5)
    anim = _animation(_commands(viewer.static_html()))
    times, values = anim[f"{ROOT}/arms/0/links/hand/contact"][".visible"]
    assert list(values[:2]) == [False, True] and times[1] == pytest.approx(0.5)


def test_show_after_play_drops_the_animation(viewer, robot, episode) -> None:
    viewer.play(episode)
    viewer.show(robot.neutral())
    commands = _commands(viewer.static_html())
    assert _animation(commands) == {}
    assert not any("/trail/" in c["path"] for c in commands if c["type"] == "set_object")
    assert [e.label for e in viewer.legend] == ["arm 0"]


def test_sensor_rays_start_on_the_hand_sphere_and_are_as_long_as_the_readings(
    robot, server, episode
) -> None:
    scene = ok.paper_scene(PLACEMENT)
    with MeshcatViewer(robot, scene, zmq_url=server.zmq_url, show_sensors=True, quiet=True) as v:
        v.play(episode, move_duration_s=0.1)
        commands = _commands(v.static_html())
    sensors = ok.ProximitySensors(scene)
    anim = _animation(commands)
    transforms = _by_path(commands, "set_transform")
    n = episode.moves
    _, hands = anim[f"{ROOT}/arms/0/sensors"][".position"]
    np.testing.assert_allclose(np.array(hands[:-1]), episode.hand, atol=1e-12)
    for s, (name, direction) in enumerate(zip(ok.SENSOR_NAMES, ok.SENSOR_DIRECTIONS, strict=True)):
        ray = _matrix(transforms[f"{ROOT}/arms/0/sensors/{name}"])
        np.testing.assert_allclose(ray[:3, 3], 0.05 * direction, atol=1e-12)  # on the sphere
        np.testing.assert_allclose(ray[:3, 1], direction, atol=1e-12)  # the beam is along y
        _, scales = anim[f"{ROOT}/arms/0/sensors/{name}/beam"][".scale"]
        lengths = np.array([sc[1] for sc in scales[: n + 1]])
        expected = np.array([sensors.read_m(h)[s] for h in episode.hand])
        np.testing.assert_allclose(lengths, np.maximum(expected, 1e-4), atol=1e-12)
    # The last reading before the collision sees the box: some ray is shorter than the range.
    assert np.min(sensors.read_m(episode.hand[-1])) < ok.SENSOR_RANGE_M


def _quaternion_y(q) -> np.ndarray:
    """The y column of the rotation of a meshcat quaternion [x, y, z, w]."""
    x, y, z, w = q
    return np.array([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)])


def test_the_rays_of_a_sensor_layout_move_with_the_links(robot, server, episode) -> None:
    from oscar_kit.viz.animation import LayoutRays

    scene = ok.paper_scene(PLACEMENT)
    with MeshcatViewer(
        robot, scene, zmq_url=server.zmq_url, show_sensors=True, sensor_layout="arm", quiet=True
    ) as v:
        v.play(episode, move_duration_s=0.1)
        commands = _commands(v.static_html())
    anim = _animation(commands)
    rays = LayoutRays(robot, scene, ok.ReachRules(sensors="arm").sensors)
    n_rays = 14
    assert f"{ROOT}/arms/0/sensors" not in anim  # not the paper's six
    seen = 0
    for k, q in enumerate(episode.q):
        origins, dirs, readings = rays.read(q)
        for i in range(n_rays):
            path = f"{ROOT}/arms/0/layout_rays/{i}"
            _, positions = anim[path][".position"]
            _, quats = anim[path][".quaternion"]
            np.testing.assert_allclose(positions[k], origins[i], atol=1e-9)
            np.testing.assert_allclose(_quaternion_y(quats[k]), dirs[i], atol=1e-9)
            _, scales = anim[f"{path}/beam"][".scale"]
            assert scales[k][1] == pytest.approx(max(readings[i], 1e-4), abs=1e-12)
            seen += readings[i] < 0.1 - 1e-9
    assert seen > 0  # some ray sees the box or the floor during the trial


def test_collision_geometry_is_drawn_on_request(robot, server) -> None:
    with MeshcatViewer(robot, zmq_url=server.zmq_url, show_collision=True, quiet=True) as v:
        v.show(robot.neutral())
        objects = _by_path(_commands(v.static_html()), "set_object")
    for shape in robot.collision_shapes:
        assert f"{ROOT}/arms/0/links/{shape.link}/collision/0" in objects


def test_fixed_camera_shifts_the_drawing_to_the_orbit_centre(viewer) -> None:
    cam = viewer.set_camera([2.0, -1.0, 1.5], [0.3, 0.1, 0.5], fov_deg=40.0)
    commands = _commands(viewer.static_html())
    transforms = _by_path(commands, "set_transform")
    np.testing.assert_allclose(_matrix(transforms[ROOT])[:3, 3], [-0.3, -0.1, -0.5])
    props = [c for c in commands if c["type"] == "set_property" and "Cameras" in c["path"]]
    values = {c["property"]: c["value"] for c in props}
    # y-up camera frame: world offset (1.7, -1.1, 1.0) is (1.7, 1.0, 1.1) there.
    np.testing.assert_allclose(values["position"], [1.7, 1.0, 1.1])
    assert values["fov"] == 40.0 and cam.fov_deg == 40.0
    with pytest.raises(InvalidArgument):
        viewer.set_camera([0.0, 0.0, 2.0], [0.0, 0.0, 0.0])


def test_jupyter_cells(viewer, episode) -> None:
    viewer.play(episode)
    live = viewer.jupyter_cell(height=300)._repr_html_()
    assert viewer.url in live and "oscar-legend" in live and "300px" in live
    static = viewer.render_static()._repr_html_()
    assert "srcdoc=" in static and "MeshCat.Viewer" in static


def test_saved_page_is_self_contained(tmp_path, viewer, episode) -> None:
    viewer.play(episode)
    path = viewer.save_html(tmp_path / "sub" / "page.html")
    page = path.read_text()
    assert path.stat().st_size > 500_000  # meshcat's JS is inside
    assert "<script src" not in page.replace(" ", "") and "http://127.0.0.1" not in page
    assert any(c["type"] == "set_animation" for c in _commands(page))


# ---------------------------------------------------------------------- CLI
def _run_view(argv: list[str], capsys) -> tuple[int, str, str]:
    """Run ``oscar-kit view`` as the CLI does: OscarError → one line on stderr and exit 2."""
    parser = argparse.ArgumentParser(prog="oscar-kit")
    view_cli.add_view_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["view", *argv])
    try:
        code = args.func(args)
    except OscarError as exc:
        print(f"oscar-kit view: error: {exc}", file=sys.stderr)
        code = 2
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def started_servers(monkeypatch) -> list[MeshcatServer]:
    """Every MeshcatServer the code under test starts."""
    started: list[MeshcatServer] = []

    class Recording(MeshcatServer):
        def __init__(self, **kwargs: Any) -> None:
            super().__init__(**kwargs)
            started.append(self)

    monkeypatch.setattr(mv, "MeshcatServer", Recording)
    return started


def test_cli_html_page_and_episode_replay(tmp_path, capsys, started_servers, robot) -> None:
    page, saved = tmp_path / "view.html", tmp_path / "ep.npz"
    args = ["--baseline", "dls", "--placement", str(PLACEMENT), "--target", str(TARGET)]
    code, out, err = _run_view([*args, "--html", str(page), "--save-episode", str(saved)], capsys)
    assert code == 0 and err == "" and "collision after 14 moves" in out
    assert page.is_file() and "saved page" in out
    assert load_episode_metadata(saved) == {"label": "dls"}
    assert len(started_servers) == 1 and not pid_alive(started_servers[0].pid)

    replay = tmp_path / "replay.html"
    code, out, _ = _run_view(
        ["--episode", str(saved), "--compare", "dls", "--html", str(replay)], capsys
    )
    assert code == 0 and out.count("collision after 14 moves") == 2
    objects = _by_path(_commands(replay.read_text()), "set_object")
    assert f"{ROOT}/arms/1/links/hand/visual/0" in objects
    assert all(not pid_alive(s.pid) for s in started_servers)
    assert not {s.pid for s in started_servers} & set(running_server_pids())


def test_cli_controller_run_and_compare(tmp_path, capsys, network, started_servers) -> None:
    net_path = network.save(tmp_path / "net.npz")
    run = tmp_path / "run"
    run.mkdir()
    network.save(run / "best.npz")
    page = tmp_path / "cmp.html"
    code, _, err = _run_view(
        [
            "--run",
            str(run),
            "--compare",
            str(net_path),
            "--compare-color",
            "blue",
            "--html",
            str(page),
        ],
        capsys,
    )
    assert code == 0, err
    objects = _by_path(_commands(page.read_text()), "set_object")
    ghost = objects[f"{ROOT}/arms/1/links/link2/visual/0"]["object"]["materials"][0]
    assert ghost["color"] == COLORS["blue"]
    code, _, err = _run_view(
        ["--controller", str(net_path), "--mode", "full_arm", "--html", str(page)], capsys
    )
    assert code == 0, err
    assert all(not pid_alive(s.pid) for s in started_servers)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--baseline", "dls", "--placement", "12"], "placement index 12 is out of range"),
        (["--baseline", "dls", "--target", "50"], "target index 50 is out of range"),
        (["--baseline", "dls", "--color", "mauve"], "unknown color 'mauve'"),
        (["--baseline", "dls", "--compare-color", "mauve"], "unknown color 'mauve'"),
        (["--baseline", "nope"], "unknown baseline 'nope'"),
        (["--baseline", "dls", "--compare", "nothing"], "unknown comparison 'nothing'"),
        (["--baseline", "dls", "--mode", "elbow"], "unknown mode 'elbow'"),
        (["--baseline", "dls", "--move-duration", "0"], "--move-duration must be > 0"),
        (["--episode", "{tmp}/missing.npz"], "episode file not found"),
        (["--episode", "{tmp}/other_robot.npz"], "recorded for robot 'puma560'"),
        (["--run", "{tmp}"], "best.npz' does not exist"),
        (["--run", "{tmp}/no_such_run"], "run folder not found"),
        (["--controller", "{tmp}/missing.npz"], "network file not found"),
    ],
)
def test_cli_errors_are_one_line_exit_2_and_leave_no_server(
    argv, message, tmp_path, capsys, started_servers, episode
) -> None:
    save_episode(tmp_path / "other_robot.npz", dataclasses.replace(episode, robot_name="puma560"))
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    code, _, err = _run_view([*argv, "--html", str(tmp_path / "x.html")], capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("oscar-kit view: error: ") and message in err
    assert not (tmp_path / "x.html").exists()
    assert all(not pid_alive(s.pid) for s in started_servers)
    assert not {s.pid for s in started_servers} & set(running_server_pids())


def test_cli_needs_exactly_one_source(capsys) -> None:
    parser = argparse.ArgumentParser(prog="oscar-kit")
    view_cli.add_view_parser(parser.add_subparsers(dest="command", required=True))
    for argv in (["view"], ["view", "--baseline", "dls", "--run", "x"]):
        with pytest.raises(SystemExit) as info:
            parser.parse_args(argv)
        assert info.value.code == 2
    capsys.readouterr()


def test_cli_live_serves_until_ctrl_c_then_stops_its_server(
    capsys, monkeypatch, started_servers
) -> None:
    seen: dict[str, Any] = {}

    def fake_wait() -> None:  # the user looks at the page, then presses Ctrl-C
        (srv,) = started_servers
        seen["pid"] = srv.pid
        with urllib.request.urlopen(srv.web_url, timeout=10) as response:
            seen["status"] = response.status
        _assert_loopback_only(srv.pid)

    monkeypatch.setattr(view_cli, "_wait_until_interrupted", fake_wait)
    code, out, _ = _run_view(["--baseline", "dls", "--sensors"], capsys)
    assert code == 0 and seen["status"] == 200
    assert "press Ctrl-C" in out and "http://127.0.0.1:" in out and "target" in out
    assert not pid_alive(seen["pid"])


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_cli_live_process_stops_its_server_on_ctrl_c_and_sigterm(signame) -> None:
    code = (
        "import argparse, sys\n"
        "from oscar_kit.viz.cli import add_view_parser\n"
        "parser = argparse.ArgumentParser()\n"
        "add_view_parser(parser.add_subparsers(dest='command'))\n"
        "args = parser.parse_args(['view', '--baseline', 'dls'])\n"
        "sys.exit(args.func(args))\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        text=True,
        stdin=subprocess.DEVNULL,
        # SIGINT must not be ignored in the child, as it is for background jobs of a shell.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.default_int_handler),
    )
    try:
        lines = []
        while not lines or "press Ctrl-C" not in lines[-1]:
            line = proc.stdout.readline()
            assert line, "".join(lines)
            lines.append(line)
        url = re.search(r"serving (\S+)", lines[-1]).group(1)
        with urllib.request.urlopen(url, timeout=10) as response:
            assert response.status == 200
        children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
        servers = [int(pid) for pid in children]
        assert servers and all(pid_alive(pid) for pid in servers)
        proc.send_signal(getattr(signal, signame))
        proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0
    assert not any(pid_alive(pid) for pid in servers)


def test_cli_attached_sends_to_the_running_server_and_returns(capsys, server) -> None:
    code, _, _ = _run_view(["--baseline", "dls", "--zmq-url", server.zmq_url], capsys)
    assert code == 0 and server.running
    conn = MeshcatConnection(server.zmq_url)
    try:
        objects = _by_path(_commands(conn.get_scene()), "set_object")
    finally:
        conn.close()
    assert f"{ROOT}/arms/0/links/link2/visual/0" in objects


# ---------------------------------------------------------------------- a real browser
def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _screenshot(
    chromium: str, page: Path, out: Path, budget_ms: int, size=(800, 600), attempts: int = 3
) -> np.ndarray:
    """Screenshot ``page`` after ``budget_ms`` of virtual time; the browser is stopped by pid.

    Headless Chromium now and then hangs before writing the screenshot on a loaded machine
    (seen once in CI); a hung browser is killed with its process group and started again.
    """
    from PIL import Image

    errors = []
    for _ in range(attempts):
        err = _run_chromium(chromium, page, out, budget_ms, size)
        if out.is_file() and out.stat().st_size > 0:
            return np.asarray(Image.open(out).convert("RGB"), dtype=np.int16)
        errors.append(err[-1000:])
    raise AssertionError(f"no screenshot in {attempts} attempts: {errors}")


def _run_chromium(chromium: str, page: Path, out: Path, budget_ms: int, size) -> str:
    """One headless Chromium screenshot run (at most 40 s); returns its stderr."""
    with tempfile.TemporaryDirectory(prefix="oscar-chromium-") as profile:
        cmd = [
            chromium,
            "--headless",
            "--no-sandbox",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={profile}",
            f"--window-size={size[0]},{size[1]}",
            f"--virtual-time-budget={budget_ms}",
            f"--screenshot={out}",
            page.as_uri(),
        ]
        # Its own process group (pgid = its pid), so its helper processes go with it; its
        # temporary files (the singleton socket's folder) go into the profile, removed below.
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env={**os.environ, "TMPDIR": profile},
        )
        err = b""
        try:
            _, err = proc.communicate(timeout=40)
        except subprocess.TimeoutExpired:
            err = b"timed out after 40 s"
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
        assert not pid_alive(proc.pid)
    return err.decode(errors="replace")


def _count(image: np.ndarray, centre, radius: int, kind: str) -> int:
    """Pixels of a colour class within ``radius`` of ``centre`` (column, row)."""
    c, r = round(float(centre[0])), round(float(centre[1]))
    patch = image[max(r - radius, 0) : r + radius + 1, max(c - radius, 0) : c + radius + 1]
    red, green, blue = patch[..., 0], patch[..., 1], patch[..., 2]
    masks = {
        "green": (green > red + 50) & (green > blue + 40),
        "purple": (red > green + 40) & (blue > green + 60),
        "orange": (red > 150) & (red > green + 50) & (green > blue + 30),
    }
    return int(masks[kind].sum())


def test_saved_page_in_headless_chromium(tmp_path, robot, server, episode) -> None:
    chromium = _chromium()
    if chromium is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is required in CI: .ci/run installs Debian's chromium package")
        pytest.skip("Chromium is not installed (apt-get install chromium); the page is untested")
    width, height = 800, 600
    with MeshcatViewer(robot, zmq_url=server.zmq_url, quiet=True) as v:
        duration = v.play(episode, labels=["dls"], move_duration_s=0.25, hold_s=0.5)
        camera = v.camera
        page = v.save_html(tmp_path / "trial.html")
    assert camera is not None and duration < 5.0
    early = _screenshot(chromium, page, tmp_path / "early.png", 150)
    late = _screenshot(chromium, page, tmp_path / "late.png", int(1000 * duration) + 1500)
    assert early.shape == late.shape == (height, width, 3)

    scene = ok.paper_scene(PLACEMENT)
    box = camera.project(scene.obstacles[0].pose[:3, 3], width, height)[0]
    target = camera.project(episode.target, width, height)[0]
    assert _count(late, box, 15, "purple") > 200
    assert _count(late, target, 10, "green") > 40
    for image, q in ((early, episode.q[0]), (late, episode.q[-1])):
        poses = robot.link_transforms(q)
        upper_arm = 0.5 * (poses["link2"][:3, 3] + poses["link3"][:3, 3])
        forearm = 0.5 * (poses["link3"][:3, 3] + poses["link4"][:3, 3])
        points = camera.project([upper_arm, forearm], width, height)
        assert max(_count(image, p, 6, "orange") for p in points) > 30
    # The arm moved between the two frames: its region differs.
    corners = []
    for q in (episode.q[0], episode.q[-1]):
        corners += [p[:3, 3] for p in robot.link_transforms(q).values()]
    px = camera.project(corners, width, height)
    c0, r0 = np.clip(np.nanmin(px, axis=0).astype(int) - 20, 0, None)
    c1, r1 = np.nanmax(px, axis=0).astype(int) + 20
    region = np.abs(late[r0:r1, c0:c1] - early[r0:r1, c0:c1]).sum(axis=2)
    assert (region > 60).mean() > 0.02
    assert np.abs(late - early).sum(axis=2).max() > 100


def test_cli_view_of_a_generated_benchmark_scene(tmp_path, capsys, started_servers, robot) -> None:
    from baselines import DLSController
    from oscar_kit.evaluation import protocol_trials
    from oscar_kit.scene_gen import load_benchmark
    from oscar_kit.task import ReachTask

    scenes = list(load_benchmark("mixed-v1").test)
    k = 1
    trials, _ = protocol_trials(robot, 0, scenes=scenes)
    trial = next(t for t in trials if t.placement == k)
    expected = ReachTask(robot, scenes[k], mode="hand").rollout(
        DLSController(robot), trial.start_q, trial.target
    )
    page, saved = tmp_path / "gen.html", tmp_path / "gen.npz"
    argv = ["--baseline", "dls", "--scenes", "mixed-v1", "--placement", str(k)]
    argv += ["--target", str(trial.target_index), "--html", str(page)]
    code, out, err = _run_view([*argv, "--save-episode", str(saved)], capsys)
    assert code == 0, err
    assert f"{expected.outcome} after {expected.moves} moves" in out
    assert f"final distance {expected.final_distance_cm:.1f} cm" in out
    solids = [p for p in _by_path(_commands(page.read_text()), "set_object") if "/solid" in p]
    names = sorted(f"{ROOT}/obstacles/{o.name}/solid" for o in scenes[k].obstacles)
    assert sorted(p for p in solids if "/obstacles/" in p) == names
    assert load_episode_metadata(saved) == {"label": "dls", "scenes": "mixed-v1", "scene": k}
    # The saved episode replays in its own scene.
    replay = tmp_path / "replay.html"
    code, out, err = _run_view(["--episode", str(saved), "--html", str(replay)], capsys)
    assert code == 0, err
    solids = [p for p in _by_path(_commands(replay.read_text()), "set_object") if "/solid" in p]
    assert sorted(p for p in solids if "/obstacles/" in p) == names
    code, _, err = _run_view([*argv[:4], "--placement", "99", "--html", str(page)], capsys)
    assert code == 2 and "placement index 99 is out of range" in err
