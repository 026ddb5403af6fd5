"""A reference implementation of the reach-task move in MuJoCo, for the speed benchmark only.

Why: "is the batched numpy engine fast?" needs a yardstick outside this toolkit. MuJoCo
(Todorov, Erez & Tassa 2012, "MuJoCo: A physics engine for model-based control") is the usual
fast simulator for arms; this module builds an MJCF of the same arm from the URDF as loaded by
:class:`oscar_kit.Oscar6` (the same joint offsets, axes and limits; cylinders with the same
radii and lengths; the hand sphere of radius 0.05 m) with one box obstacle and the floor, and
runs the trials one by one in a plain Python loop. Per move it does what a batched move does:
the network's forward pass (numpy) on the target offset in the camera frame and the sensors,
set ``qpos``, ``mj_kinematics``, ``mj_collision`` (contacts
of the checked geoms with the box and floor; in full-arm mode also between non-adjacent links),
and six ``mj_ray`` sensors from the hand sphere's surface along world ±x ±y ±z (10 cm range).
It checks only the end of each move (no full-arm sub-steps), uses MuJoCo's own narrow phase
and is not expected to reproduce the toolkit's trials bit for bit: it is a cost yardstick.

MuJoCo is an optional dependency (``pip install mujoco``, the ``bench`` extra).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import Mode, check_mode
from oscar_kit.controller import TARGET_CAP_CM, decode_actions
from oscar_kit.errors import DependencyNotInstalled, InvalidArgument
from oscar_kit.network import forward
from oscar_kit.robot import Oscar6
from oscar_kit.rollout.base import (
    CODE_COLLISION,
    CODE_ILLEGAL,
    CODE_MAX_MOVES,
    CODE_STOPPED,
    BatchResult,
    TrialBatch,
    check_networks,
)
from oscar_kit.scene import Obstacle
from oscar_kit.sensors import SENSOR_DIRECTIONS, SENSOR_RANGE_M
from oscar_kit.task import MAX_MOVES

FloatArray = npt.NDArray[np.float64]


def import_mujoco() -> Any:
    """The ``mujoco`` module, or :class:`DependencyNotInstalled` saying how to get it."""
    try:
        import mujoco
    except ImportError as exc:
        raise DependencyNotInstalled(
            "the MuJoCo reference needs MuJoCo: pip install mujoco "
            "(or pip install 'oscar_kit[bench]')"
        ) from exc
    return mujoco


def _quat(rotation: npt.ArrayLike) -> str:
    """A rotation matrix as an MJCF ``quat`` attribute (w x y z)."""
    r = np.asarray(rotation, dtype=np.float64)
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    if w > 1e-8:
        x = (r[2, 1] - r[1, 2]) / (4.0 * w)
        y = (r[0, 2] - r[2, 0]) / (4.0 * w)
        z = (r[1, 0] - r[0, 1]) / (4.0 * w)
    else:  # a half turn: take the axis from the largest diagonal entry
        i = int(np.argmax(np.diag(r)))
        v = np.zeros(3)
        v[i] = math.sqrt(max(0.0, 1.0 + 2.0 * r[i, i] - np.trace(r))) / 2.0
        for j in range(3):
            if j != i:
                v[j] = (r[i, j] + r[j, i]) / (4.0 * v[i])
        x, y, z = v
    return f"{w:.17g} {x:.17g} {y:.17g} {z:.17g}"


def _vec(v: npt.ArrayLike) -> str:
    return " ".join(f"{float(c):.17g}" for c in np.asarray(v, dtype=np.float64))


def build_mjcf(robot: Oscar6, obstacle: Obstacle, mode: Mode = "hand") -> str:
    """MJCF text of ``robot`` (revolute chain, cylinder/sphere collision shapes), a box, a floor.

    Contact filtering reproduces the checked pairs: in ``"hand"`` mode only the hand sphere
    against box and floor; in ``"full_arm"`` mode every link but the base column against box
    and floor, and links against each other (MuJoCo skips parent-child pairs).

    Raises:
        InvalidArgument: The obstacle is not a box, or a link shape is not a cylinder/sphere.
    """
    mode = check_mode(mode)
    if obstacle.pose is None or obstacle.extents is None:
        raise InvalidArgument("the MuJoCo reference supports box obstacles only")
    model = robot.model
    root = robot.link_names[0]
    shapes: dict[str, list[str]] = {}
    for shape in robot.collision_shapes:
        kind = shape.kind
        if kind not in ("cylinder", "sphere"):
            raise InvalidArgument(f"link {shape.link!r}: MuJoCo reference needs cylinders/spheres")
        size = (
            f"{shape.size[0]:.17g}"
            if kind == "sphere"
            else f"{shape.size[0]:.17g} {0.5 * shape.size[1]:.17g}"
        )
        hand = shape.link == robot.hand_frame
        if shape.link == root:  # the base column stands on the floor: links only
            contype, conaffinity = (0, 0) if mode == "hand" else (2, 2)
        elif mode == "hand":
            contype, conaffinity = (1, 0) if hand else (0, 0)
        else:
            contype, conaffinity = 3, 2
        origin = shape.origin
        shapes.setdefault(shape.link, []).append(
            f'<geom type="{kind}" size="{size}" pos="{_vec(origin[:3, 3])}" '
            f'quat="{_quat(origin[:3, :3])}" group="1" contype="{contype}" '
            f'conaffinity="{conaffinity}"/>'
        )
    # Each joint's child body; frames fixed to the last joint become welded bodies.
    by_joint: dict[int, list[str]] = {}
    for name in robot.link_names:
        f = model.frames[robot.frame_id(name)]
        by_joint.setdefault(int(f.parentJoint), []).append(name)
    lines = []
    for jid in range(1, model.njoints):
        placement = model.jointPlacements[jid]
        axis = _joint_axis(robot, jid)
        lines.append(
            f'<body name="j{jid}" pos="{_vec(placement.translation)}" '
            f'quat="{_quat(placement.rotation)}">'
            f'<joint name="{model.names[jid]}" type="hinge" axis="{_vec(axis)}" '
            f'range="{robot.lower[jid - 1]:.17g} {robot.upper[jid - 1]:.17g}" limited="true"/>'
        )
        for link in by_joint.get(jid, []):
            frame = model.frames[robot.frame_id(link)].placement
            lines.append(
                f'<body name="{link}" pos="{_vec(frame.translation)}" '
                f'quat="{_quat(frame.rotation)}">' + "".join(shapes.get(link, [])) + "</body>"
            )
    lines.append("</body>" * (model.njoints - 1))
    base = "".join("".join(shapes.get(name, [])) for name in by_joint.get(0, []))
    # The base column (a world geom) and the first link share joint 1: never a contact.
    exclude = "".join(f'<exclude body1="world" body2="{link}"/>' for link in by_joint.get(1, []))
    pose, half = obstacle.pose, 0.5 * np.asarray(obstacle.extents)
    return (
        '<mujoco model="oscar6_reference"><compiler angle="radian"/>'
        '<option gravity="0 0 0"/><worldbody>'
        '<geom name="floor" type="plane" size="10 10 0.1" group="0" contype="0" '
        'conaffinity="1"/>'
        f'<geom name="box" type="box" size="{_vec(half)}" pos="{_vec(pose[:3, 3])}" '
        f'quat="{_quat(pose[:3, :3])}" group="0" contype="0" conaffinity="1"/>'
        f"{base}{''.join(lines)}</worldbody><contact>{exclude}</contact></mujoco>"
    )


def _joint_axis(robot: Oscar6, jid: int) -> FloatArray:
    name = robot.model.joints[jid].shortname()
    aligned = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}
    if name in aligned:
        return np.eye(3)[aligned[name]]
    return np.asarray(robot.model.joints[jid].extract().axis, dtype=np.float64)


class MujocoReference:
    """Single-environment MuJoCo loop over trials in one scene (the benchmark yardstick).

    Args:
        robot: The arm (the default OSCAR-6 if omitted).
        obstacle: The box (``oscar_kit.paper_placements()[2].obstacle()`` if omitted).
        mode: ``"hand"`` or ``"full_arm"`` (which geoms are checked).

    Raises:
        DependencyNotInstalled: MuJoCo is not installed.
    """

    def __init__(
        self, robot: Oscar6 | None = None, obstacle: Obstacle | None = None, mode: Mode = "hand"
    ) -> None:
        self.mj = import_mujoco()
        from oscar_kit.scene import paper_placements

        self.robot = Oscar6() if robot is None else robot
        self.obstacle = paper_placements()[2].obstacle() if obstacle is None else obstacle
        self.mode = check_mode(mode)
        self.xml = build_mjcf(self.robot, self.obstacle, self.mode)
        self.model = self.mj.MjModel.from_xml_string(self.xml)
        self.data = self.mj.MjData(self.model)
        self.floor_id = self.mj.mj_name2id(self.model, self.mj.mjtObj.mjOBJ_GEOM, "floor")
        self.hand_id = self.mj.mj_name2id(
            self.model, self.mj.mjtObj.mjOBJ_BODY, self.robot.hand_frame
        )
        self.camera_id = self.mj.mj_name2id(
            self.model, self.mj.mjtObj.mjOBJ_BODY, self.robot.camera_frame
        )
        radius = next(
            s.size[0] for s in self.robot.collision_shapes if s.link == self.robot.hand_frame
        )
        self.offsets = radius * SENSOR_DIRECTIONS
        self.directions = [np.ascontiguousarray(d) for d in SENSOR_DIRECTIONS]
        self.geomgroup = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # obstacles and floor

    def hand_position(self, q: npt.ArrayLike) -> FloatArray:
        """Hand position [m] at ``q`` (for checking the MJCF against the URDF model)."""
        self.data.qpos[:] = q
        self.mj.mj_kinematics(self.model, self.data)
        return np.array(self.data.xpos[self.hand_id])

    def run(
        self,
        w_in: npt.ArrayLike,
        w_out: npt.ArrayLike,
        trials: TrialBatch,
        *,
        step_limit_deg: float = 5.0,
        max_moves: int = MAX_MOVES,
    ) -> BatchResult:
        """Run network *i* on trial *i*, one trial after the other (placements are ignored)."""
        mj, m, d = self.mj, self.model, self.data
        n = len(trials)
        wi, wo = check_networks(w_in, w_out, n)
        ctrl = list(self.robot.controlled)
        lower, upper = self.robot.lower, self.robot.upper
        step = math.radians(step_limit_deg)
        geomid = np.zeros(1, dtype=np.int32)
        outcome = np.full(n, CODE_MAX_MOVES, dtype=np.int64)
        moves = np.zeros(n, dtype=np.int64)
        final_q = np.array(trials.start_q)
        score, d0s, d1s = np.zeros(n), np.zeros(n), np.zeros(n)
        sensors = np.empty(6)
        for i in range(n):
            q = np.array(trials.start_q[i])
            target = trials.target[i]
            d.qpos[:] = q
            mj.mj_kinematics(m, d)
            hand = d.xpos[self.hand_id].copy()
            d0 = float(np.linalg.norm(hand - target))
            for _ in range(max_moves):
                for k in range(6):
                    dist = mj.mj_ray(
                        m,
                        d,
                        hand + self.offsets[k],
                        self.directions[k],
                        self.geomgroup,
                        1,
                        self.hand_id,
                        geomid,
                    )
                    sensors[k] = SENSOR_RANGE_M if dist < 0.0 else min(dist, SENSOR_RANGE_M)
                camera = d.xmat[self.camera_id].reshape(3, 3)
                offset = np.clip((target - hand) @ camera * 100.0, -TARGET_CAP_CM, TARGET_CAP_CM)
                out = forward(wi[i], wo[i], np.concatenate([offset, sensors * 100.0]))
                stop, dq = decode_actions(out[None, :], step)
                if stop[0]:
                    outcome[i] = CODE_STOPPED
                    break
                q_to = q.copy()
                q_to[ctrl] += dq[0]
                if np.any(q_to < lower) or np.any(q_to > upper):
                    outcome[i] = CODE_ILLEGAL
                    break
                d.qpos[:] = q_to
                mj.mj_kinematics(m, d)
                mj.mj_collision(m, d)
                if d.ncon:
                    touched = d.contact.geom[: d.ncon]
                    outcome[i] = (
                        CODE_ILLEGAL if np.any(touched == self.floor_id) else CODE_COLLISION
                    )
                    break
                q = q_to
                hand = d.xpos[self.hand_id].copy()
                moves[i] += 1
            final_q[i] = q
            d.qpos[:] = q
            mj.mj_kinematics(m, d)
            d1 = float(np.linalg.norm(d.xpos[self.hand_id] - target))
            d0s[i], d1s[i] = d0, d1
            score[i] = (d0 - d1) / d0 if d0 > 0.0 else 0.0
        return BatchResult(outcome, score, d1s * 100.0, d0s * 100.0, moves, final_q)


__all__ = ["MujocoReference", "build_mjcf", "import_mujoco"]
