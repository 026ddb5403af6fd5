"""Contacts of many arm configurations at once: vectorised broad phase, python-fcl narrow phase.

Why: a full-arm rollout move checks up to ~30 sub-step configurations of 8 link shapes against
a box, the floor and each other; calling python-fcl for every pair of every configuration is
what makes the serial rollout slow. :class:`BatchContacts` keeps the serial semantics of
:class:`oscar_kit.collision.CollisionChecker` exactly and changes only how much work is done:

* body poses come from :class:`~oscar_kit.world.kinematics.ChainKinematics` (bit-identical to
  Pinocchio's), composed with the shape origin as ``CollisionChecker`` composes them;
* the floor test is the checker's closed form (lowest point of the shape below z = 0),
  evaluated for all bodies at once with the same arithmetic;
* obstacles and link pairs go through a conservative broad phase (capsules against oriented
  boxes and against each other, :mod:`oscar_kit.world.geometry`) with a margin well above
  python-fcl's tolerance, and every pair that may touch is settled by
  :meth:`CollisionChecker.body_touches_obstacle` / :meth:`CollisionChecker.bodies_touch` —
  the same bounding-sphere pre-test and the same ``fcl.collide`` call as the serial checker.

The broad phase also accepts an inflation per body (and per pair): the largest displacement of
any point of the body during a move, so one test at the start of a move rules out contact for
the whole move (see :mod:`oscar_kit.world.motion`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import CollisionChecker, Mode
from oscar_kit.errors import InvalidArgument
from oscar_kit.robot import Oscar6
from oscar_kit.scene import Scene
from oscar_kit.world.arrays import any_rows, sum_sq3
from oscar_kit.world.geometry import capsule_box_separated, segment_distance, to_box_frame
from oscar_kit.world.kinematics import ChainKinematics, Pose
from oscar_kit.world.sensors import SceneBoxes

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

#: Broad-phase margin [m]: pairs closer than this go to python-fcl. python-fcl's GJK tolerance
#: is ~1e-6 m, so nothing it could call touching is ruled out.
BROAD_MARGIN_M = 1e-3
#: Slack of the floor pre-test [m] (the floor itself is decided in closed form).
FLOOR_SLACK_M = 1e-9


@dataclass(frozen=True)
class BodyPoses:
    """World poses of the checked bodies for a batch of configurations.

    Attributes:
        rotation: Shape orientations, (n, bodies, 3, 3).
        translation: Shape centres [m], (n, bodies, 3).
        half_axis: Half of each shape's capsule axis (centre to one end) [m], (n, bodies, 3).
        camera_rotation: Orientation of the robot's camera frame (columns = camera axes),
            (n, 3, 3), when asked for.
    """

    rotation: FloatArray
    translation: FloatArray
    half_axis: FloatArray
    camera_rotation: FloatArray | None = None

    def take(self, rows: IntArray) -> BodyPoses:
        """The poses of rows ``rows``."""

        def pick(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else a[rows]

        return BodyPoses(
            self.rotation[rows],
            self.translation[rows],
            self.half_axis[rows],
            pick(self.camera_rotation),
        )


class BatchContacts:
    """Contact queries of one arm in a list of scenes, for many configurations at once.

    Args:
        robot: The arm.
        scenes: Scenes indexed by the ``scene`` arguments.
        mode: ``"hand"`` or ``"full_arm"``, as :class:`~oscar_kit.collision.CollisionChecker`.
        kinematics: Shared batched kinematics of ``robot`` (built if omitted).
        checkers: Prebuilt checkers of ``robot`` in ``mode``, one per scene (built if omitted).
    """

    def __init__(
        self,
        robot: Oscar6,
        scenes: Sequence[Scene],
        mode: Mode,
        kinematics: ChainKinematics | None = None,
        *,
        checkers: Sequence[CollisionChecker] | None = None,
    ) -> None:
        self.robot = robot
        self.scenes = tuple(scenes)
        self.kin = ChainKinematics(robot) if kinematics is None else kinematics
        if checkers is None:
            checkers = [CollisionChecker(robot, s, mode) for s in self.scenes]
        elif len(checkers) != len(self.scenes) or any(
            c.robot is not robot or c.scene is not s or c.mode != mode
            for c, s in zip(checkers, self.scenes, strict=False)
        ):
            raise InvalidArgument("checkers must be one per scene, built for the robot and mode")
        self.checkers = tuple(checkers)
        self.mode = self.checkers[0].mode
        bodies = self.checkers[0].bodies
        self.body_names = tuple(b.link for b in bodies)
        self.attachments = tuple(self.kin.frame_attachment(b.link, b.shape.origin) for b in bodies)
        self.self_pairs: tuple[tuple[int, int], ...] = tuple(self.checkers[0].self_pairs)
        self._upto = max(a.joint for a in self.attachments)
        self._camera = self.kin.frame_attachment(robot.camera_frame)
        self._body_joint = [a.joint for a in self.attachments]
        simple = all(
            len(a.placements) <= 1 and all(r is None for r, _ in a.placements)
            for a in self.attachments
        )
        self._offsets: FloatArray | None = None
        if simple:
            self._offsets = np.array(
                [a.placements[0][1] if a.placements else np.zeros(3) for a in self.attachments]
            )
        nb = len(bodies)
        self.bound_radius = np.array([b.radius for b in bodies])
        self.capsule_radius = np.empty(nb)
        self.half_length = np.zeros(nb)
        for i, b in enumerate(bodies):
            if b.shape.kind == "cylinder":
                self.capsule_radius[i] = b.shape.size[0]
                self.half_length[i] = 0.5 * b.shape.size[1]
            elif b.shape.kind == "sphere":
                self.capsule_radius[i] = b.shape.size[0]
            else:  # boxes and meshes: their bounding sphere
                self.capsule_radius[i] = b.radius
        self.floor_checked = np.array([not b.floor_exempt for b in bodies])
        self._kinds = tuple(b.shape.kind for b in bodies)
        self._sizes = tuple(b.shape.size for b in bodies)
        self._vertices = tuple(getattr(b, "vertices", None) for b in bodies)
        self._cyl = np.array([k == "cylinder" for k in self._kinds])
        self._sph = np.array([k == "sphere" for k in self._kinds])
        self._any_cyl, self._any_sph = bool(self._cyl.any()), bool(self._sph.any())
        self._cyl_half = np.array(
            [
                0.5 * s[1] if k == "cylinder" else 0.0
                for k, s in zip(self._kinds, self._sizes, strict=True)
            ]
        )
        self._cyl_r = np.array(
            [
                s[0] if k in ("cylinder", "sphere") else 0.0
                for k, s in zip(self._kinds, self._sizes, strict=True)
            ]
        )
        self.boxes = SceneBoxes(self.scenes, mesh_bounds=True)
        self.floor = np.array([s.floor for s in self.scenes])
        pairs = np.array(self.self_pairs, dtype=np.int64).reshape(-1, 2)
        self._pair_a, self._pair_b = pairs[:, 0], pairs[:, 1]

    @property
    def n_bodies(self) -> int:
        """Number of checked bodies."""
        return len(self.attachments)

    # ------------------------------------------------------------------ poses
    def body_poses(self, q: FloatArray, *, camera: bool = False) -> BodyPoses:
        """World poses of every checked body for configurations ``q`` (n, nq) [rad].

        With ``camera``, also the orientation of the robot's camera frame (what an observation
        needs).
        """
        joints = self.kin.joint_poses(q, upto=max(self._upto, self._camera.joint))
        if self._offsets is not None:
            # Every body is its joint's frame plus one translation (no rotation): the same sums
            # as ``place``, for all bodies at once.
            rotation = np.stack([joints[j].rotation for j in self._body_joint], axis=1)
            translation = np.stack([joints[j].translation for j in self._body_joint], axis=1)
            v = self._offsets
            translation = translation + (
                (rotation[..., 0] * v[:, 0, None] + rotation[..., 1] * v[:, 1, None])
                + rotation[..., 2] * v[:, 2, None]
            )
        else:
            poses: list[Pose] = [self.kin.place(joints, a) for a in self.attachments]
            rotation = np.stack([p.rotation for p in poses], axis=1)
            translation = np.stack([p.translation for p in poses], axis=1)
        half_axis = rotation[:, :, :, 2] * self.half_length[:, None]
        if not camera:
            return BodyPoses(rotation, translation, half_axis)
        cam = self.kin.place(joints, self._camera).rotation
        return BodyPoses(rotation, translation, half_axis, cam)

    def hand_body(self) -> int:
        """Index of the hand sphere among the bodies."""
        return self.body_names.index(self.robot.hand_frame)

    # ------------------------------------------------------------------ floor
    def lowest_z(self, poses: BodyPoses) -> FloatArray:
        """Height of each body's lowest point [m], (n, bodies), as ``_Body.lowest_z``.

        Floor-exempt bodies (the base column) read ``+inf``.
        """
        rot, t_z = poses.rotation, poses.translation[:, :, 2]
        out = np.full(t_z.shape, np.inf)
        if self._any_sph:
            s = self._sph
            out[:, s] = t_z[:, s] - self._cyl_r[s]
        if self._any_cyl:
            c = self._cyl
            axis_z = np.abs(rot[:, c, 2, 2])
            radial = np.sqrt(np.maximum(0.0, 1.0 - axis_z * axis_z))
            out[:, c] = t_z[:, c] - self._cyl_half[c] * axis_z - self._cyl_r[c] * radial
        for i, kind in enumerate(self._kinds):
            if kind == "box":
                size = self._sizes[i]
                r_z = rot[:, i, 2, :]
                total = np.abs(r_z[:, 0]) * size[0] + np.abs(r_z[:, 1]) * size[1]
                out[:, i] = t_z[:, i] - 0.5 * (total + np.abs(r_z[:, 2]) * size[2])
            elif kind == "mesh":
                vertices = self._vertices[i]
                out[:, i] = [
                    float(t_z[row, i] + np.min(vertices @ rot[row, i, 2]))
                    for row in range(len(t_z))
                ]
        out[:, ~self.floor_checked] = np.inf
        return out

    # ------------------------------------------------------------------ broad phase
    def obstacle_near(
        self, poses: BodyPoses, scene: IntArray, inflate: FloatArray | float = 0.0
    ) -> BoolArray:
        """(n, bodies, boxes): pairs the broad phase cannot rule out.

        Args:
            poses: Body poses.
            scene: Scene of each row, (n,).
            inflate: Extra radius per row and body [m], (n, bodies), or a scalar.
        """
        b = self.boxes
        n, nb = poses.translation.shape[:2]
        inflate = np.asarray(inflate, dtype=np.float64)
        if inflate.ndim == 0:
            inflate = np.full((n, nb), float(inflate))
        # Bounding spheres first: most bodies are far from every box.
        gap = poses.translation[:, :, None, :] - b.center[scene][:, None, :, :]
        reach = (self.bound_radius + inflate + BROAD_MARGIN_M)[:, :, None] + b.radius[scene][
            :, None, :
        ]
        near = (sum_sq3(gap) <= reach * reach) & (b.index[scene] >= 0)[:, None, :]
        r, k, j = np.nonzero(near)
        if len(r):
            near[r, k, j] = self.obstacle_pairs_near(
                poses.translation[r, k],
                poses.half_axis[r, k],
                self.capsule_radius[k] + inflate[r, k],
                scene[r],
                j,
            )
        return near

    def obstacle_pairs_near(
        self,
        center: FloatArray,
        half_axis: FloatArray,
        radius: FloatArray,
        scene: IntArray,
        box: IntArray,
    ) -> BoolArray:
        """(m,): listed (capsule, box) pairs the broad phase cannot rule out.

        Args:
            center: Capsule centres [m], (m, 3).
            half_axis: Capsule half axes [m], (m, 3).
            radius: Capsule radii including any inflation (not the margin) [m], (m,).
            scene: Scene of each pair, (m,).
            box: Box slot in that scene (:class:`SceneBoxes`), (m,).
        """
        b = self.boxes
        rot = b.rotation[scene, box]
        m = to_box_frame(center - b.center[scene, box], rot)
        h = to_box_frame(half_axis, rot)
        apart = capsule_box_separated(m, h, radius + BROAD_MARGIN_M, b.half[scene, box])
        return ~apart & (b.index[scene, box] >= 0)

    def self_pairs_near(
        self, poses: BodyPoses, row: IntArray, pair: IntArray, inflate: FloatArray
    ) -> BoolArray:
        """(m,): listed (row, self pair) combinations the broad phase cannot rule out."""
        a, b = self._pair_a[pair], self._pair_b[pair]
        slack = inflate + BROAD_MARGIN_M
        ta, tb = poses.translation[row, a], poses.translation[row, b]
        gap = ta - tb
        reach = self.bound_radius[a] + self.bound_radius[b] + slack
        near = sum_sq3(gap) <= reach * reach
        sel = np.flatnonzero(near)
        if len(sel):
            d = segment_distance(
                ta[sel],
                poses.half_axis[row[sel], a[sel]],
                tb[sel],
                poses.half_axis[row[sel], b[sel]],
            )
            limit = self.capsule_radius[a[sel]] + self.capsule_radius[b[sel]] + slack[sel]
            near[sel] = d <= limit
        return near

    def self_near(
        self,
        poses: BodyPoses,
        inflate: FloatArray | float = 0.0,
        pairs: IntArray | None = None,
    ) -> BoolArray:
        """(n, pairs): self pairs the broad phase cannot rule out (inflation per row and pair).

        With ``pairs``, only those pairs are tested; the other columns are ``False``.
        """
        n = len(poses.translation)
        out = np.zeros((n, len(self.self_pairs)), dtype=bool)
        if not self.self_pairs:
            return out
        cols = np.arange(len(self.self_pairs)) if pairs is None else np.asarray(pairs)
        if not len(cols):
            return out
        slack = np.asarray(inflate, dtype=np.float64)
        slack = np.full(out.shape, float(slack)) if slack.ndim == 0 else slack
        out[:, cols] = self._self_near(poses, slack[:, cols], cols)
        return out

    def _self_near(self, poses: BodyPoses, inflate: FloatArray, cols: IntArray) -> BoolArray:
        a, b = self._pair_a[cols], self._pair_b[cols]
        slack = inflate + BROAD_MARGIN_M
        ta, tb = poses.translation[:, a], poses.translation[:, b]
        gap = ta - tb
        reach = self.bound_radius[a] + self.bound_radius[b] + slack
        near = sum_sq3(gap) <= reach * reach
        r, k = np.nonzero(near)
        if len(r):
            d = segment_distance(
                ta[r, k], poses.half_axis[r, a[k]], tb[r, k], poses.half_axis[r, b[k]]
            )
            near[r, k] = d <= self.capsule_radius[a[k]] + self.capsule_radius[b[k]] + slack[r, k]
        return near

    # ------------------------------------------------------------------ narrow phase
    def confirm_obstacle(self, poses: BodyPoses, row: int, body: int, box: int, scene: int) -> bool:
        """The serial checker's exact test of one (body, obstacle) pair of one row."""
        obstacle = int(self.boxes.index[scene, box])
        return self.checkers[scene].body_touches_obstacle(
            body, obstacle, poses.rotation[row, body], poses.translation[row, body]
        )

    def confirm_self(self, poses: BodyPoses, row: int, pair: int, scene: int) -> bool:
        """The serial checker's exact test of one self pair of one row."""
        i, j = self.self_pairs[pair]
        return self.checkers[scene].bodies_touch(
            pair,
            poses.rotation[row, i],
            poses.translation[row, i],
            poses.rotation[row, j],
            poses.translation[row, j],
        )

    # ------------------------------------------------------------------ whole configurations
    def contacts(self, q: FloatArray, scene: IntArray) -> tuple[BoolArray, BoolArray]:
        """Per configuration: (below the floor, touching an obstacle or another link).

        The first equals ``CollisionReport.floor`` and the second ``.obstacle or
        .self_collision`` of ``CollisionChecker.check``.
        """
        poses = self.body_poses(q)
        floor = any_rows(self.lowest_z(poses) < 0.0) & self.floor[scene]
        touch = np.zeros(len(q), dtype=bool)
        for row, body, box in zip(*np.nonzero(self.obstacle_near(poses, scene)), strict=True):
            if not touch[row] and self.confirm_obstacle(poses, row, body, box, int(scene[row])):
                touch[row] = True
        for row, pair in zip(*np.nonzero(self.self_near(poses)), strict=True):
            if not touch[row] and self.confirm_self(poses, row, pair, int(scene[row])):
                touch[row] = True
        return floor, touch


def concat_poses(a: BodyPoses, b: BodyPoses) -> BodyPoses:
    """The rows of ``a`` then those of ``b`` (camera frames kept if both have them)."""
    camera = None
    if a.camera_rotation is not None and b.camera_rotation is not None:
        camera = np.concatenate([a.camera_rotation, b.camera_rotation])
    return BodyPoses(
        np.concatenate([a.rotation, b.rotation]),
        np.concatenate([a.translation, b.translation]),
        np.concatenate([a.half_axis, b.half_axis]),
        camera,
    )


def check_scene_index(scene: npt.ArrayLike, n_scenes: int) -> IntArray:
    """Scene (placement) indices as int64, or raise listing the valid range."""
    arr = np.asarray(scene)
    if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
        raise InvalidArgument(f"placement indices must be a 1-D integer array, got {arr!r}")
    if arr.size and (arr.min() < 0 or arr.max() >= n_scenes):
        raise InvalidArgument(f"placement indices must be in 0..{n_scenes - 1}")
    return arr.astype(np.int64)


__all__ = [
    "BROAD_MARGIN_M",
    "FLOOR_SLACK_M",
    "BatchContacts",
    "BodyPoses",
    "check_scene_index",
    "concat_poses",
]
