"""Forward kinematics of a URDF arm for a whole batch of configurations at once (numpy).

Why: the batched rollout needs the hand and every collision body of hundreds of configurations
per lock-step move, and one Pinocchio call per configuration costs more in Python overhead than
the arithmetic itself. The chain (joint placements, joint axes, frame placements) is read once
from the Pinocchio model (Carpentier et al. 2019, "The Pinocchio C++ library"), and poses are
composed as Pinocchio's forward kinematics composes them: ``liMi = placement * M(q)``, then
``oMi = oMi[parent] * liMi``, then ``oMf = oMi * frame.placement``, with each product summed in
the same order. On a Pinocchio build without fused multiply-add this gives the very same bits as
:meth:`oscar_kit.Oscar6.link_transforms` (the tests require 1e-12 and report exact equality);
the batched rollout relies on it to reproduce the serial rollout trial for trial.

Every operation acts row by row, so the pose of one configuration does not depend on the batch
it is computed in. Supported joints: revolute about x, y, z or an unaligned axis.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from oscar_kit.errors import InvalidConfiguration, URDFError
from oscar_kit.robot import Oscar6

FloatArray = npt.NDArray[np.float64]
#: Pinocchio joint models by the column pair their rotation mixes (axis x, y, z).
_ALIGNED = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


@dataclass(frozen=True)
class Pose:
    """World poses of one frame for a batch of configurations.

    Attributes:
        rotation: Rotation matrices, shape (n, 3, 3).
        translation: Origins [m], shape (n, 3).
    """

    rotation: FloatArray
    translation: FloatArray

    def homogeneous(self) -> FloatArray:
        """The poses as 4x4 homogeneous matrices, shape (n, 4, 4) [m]."""
        n = len(self.translation)
        out = np.zeros((n, 4, 4))
        out[:, :3, :3] = self.rotation
        out[:, :3, 3] = self.translation
        out[:, 3, 3] = 1.0
        return out


@dataclass(frozen=True)
class Attachment:
    """A frame rigidly attached to a joint: ``oMi[joint] * placement * local``.

    Attributes:
        joint: Pinocchio joint id the frame moves with (0 = the fixed world).
        placements: Fixed poses applied in order, each ``(rotation or None for identity,
            translation [m])``; Pinocchio's frame placement, then a shape's origin.
    """

    joint: int
    placements: tuple[tuple[FloatArray | None, FloatArray], ...]


def _const(a: npt.ArrayLike) -> FloatArray:
    arr = np.array(a, dtype=np.float64)
    arr.setflags(write=False)
    return arr


def _rotation_or_none(rotation: npt.ArrayLike) -> FloatArray | None:
    r = _const(rotation)
    return None if np.array_equal(r, np.eye(3)) else r


def _apply_const(rotation: FloatArray, v: FloatArray) -> FloatArray:
    """``rotation @ v`` for a constant vector, summed over columns in order, zeros skipped.

    Skipping a zero component is exact: its product is a signed zero, which adds nothing.
    """
    out: FloatArray | None = None
    for k in range(3):
        if v[k] != 0.0:
            term = rotation[:, :, k] * v[k]
            out = term if out is None else out + term
    return np.zeros(rotation.shape[:-1]) if out is None else out


def _matmul_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """Batched 3x3 products ``a @ b`` with each entry summed over k = 0, 1, 2 in order."""
    out = a[:, :, 0, None] * b[..., 0, None, :]
    out = out + a[:, :, 1, None] * b[..., 1, None, :]
    return out + a[:, :, 2, None] * b[..., 2, None, :]


def _rotate_columns(r: FloatArray, axis: int, c: FloatArray, s: FloatArray) -> FloatArray:
    """``r @ Rot(axis, q)`` for a rotation about a coordinate axis (two columns change)."""
    out = r.copy()
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    ci, cj = r[:, :, i], r[:, :, j]
    if axis == 1:  # Rot_y mixes columns 2 and 0 as [[c, 0, s], [0, 1, 0], [-s, 0, c]]
        out[:, :, 0] = cj * c - ci * s
        out[:, :, 2] = cj * s + ci * c
    else:
        out[:, :, i] = ci * c + cj * s
        out[:, :, j] = cj * c - ci * s
    return out


def _identity(n: int) -> FloatArray:
    """``n`` identity matrices, shape (n, 3, 3)."""
    out = np.zeros((n, 9))
    out[:, ::4] = 1.0
    return out.reshape(n, 3, 3)


def _aligned_rotation(axis: int, c: FloatArray, s: FloatArray) -> FloatArray:
    """Rotations about coordinate axis ``axis`` (n, 3, 3): ``_rotate_columns`` of the identity.

    The entries are the same numbers (``1 * c + 0 * s`` is ``c``), built directly.
    """
    out = _identity(len(c))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[:, i, i] = c
    out[:, j, j] = c
    out[:, j, i] = s
    out[:, i, j] = -s
    return out


def _axis_rotation(axis: FloatArray, c: FloatArray, s: FloatArray) -> FloatArray:
    """Rotation matrices about a unit axis (Rodrigues), shape (n, 3, 3)."""
    x, y, z = axis
    t = 1.0 - c
    rot = np.empty((len(c), 3, 3))
    rot[:, 0, 0] = c + t * x * x
    rot[:, 0, 1] = t * x * y - s * z
    rot[:, 0, 2] = t * x * z + s * y
    rot[:, 1, 0] = t * x * y + s * z
    rot[:, 1, 1] = c + t * y * y
    rot[:, 1, 2] = t * y * z - s * x
    rot[:, 2, 0] = t * x * z - s * y
    rot[:, 2, 1] = t * y * z + s * x
    rot[:, 2, 2] = c + t * z * z
    return rot


@dataclass(frozen=True)
class _Joint:
    parent: int
    rotation: FloatArray | None
    translation: FloatArray
    axis: int  # 0, 1, 2 for x, y, z; -1 for an unaligned axis
    axis_vector: FloatArray


class ChainKinematics:
    """Batched forward kinematics of an :class:`~oscar_kit.robot.Oscar6` model.

    Args:
        robot: The arm; its Pinocchio model is read once (never modified).

    Raises:
        URDFError: The model has a joint that is not revolute.
    """

    def __init__(self, robot: Oscar6) -> None:
        model = robot.model
        self.robot = robot
        self.nq = int(model.nq)
        joints: list[_Joint] = []
        for jid in range(1, model.njoints):
            jm = model.joints[jid]
            name = jm.shortname()
            if name in _ALIGNED:
                axis, vector = _ALIGNED[name], np.eye(3)[_ALIGNED[name]]
            elif name == "JointModelRevoluteUnaligned":
                axis, vector = -1, np.asarray(jm.extract().axis, dtype=np.float64)
            else:
                raise URDFError(
                    f"joint {model.names[jid]!r} is a {name}; batched kinematics supports "
                    "revolute joints (JointModelRX/RY/RZ, JointModelRevoluteUnaligned)",
                    robot.urdf_path,
                )
            placement = model.jointPlacements[jid]
            joints.append(
                _Joint(
                    parent=int(model.parents[jid]),
                    rotation=_rotation_or_none(placement.rotation),
                    translation=_const(placement.translation),
                    axis=axis,
                    axis_vector=_const(vector),
                )
            )
        self._joints = tuple(joints)
        hand = model.frames[robot.frame_id(robot.hand_frame)]
        self.hand = self.frame_attachment(robot.hand_frame)
        self._hand_joint = int(hand.parentJoint)

    # ------------------------------------------------------------------ attachments
    def frame_attachment(self, frame: str, local: npt.ArrayLike | None = None) -> Attachment:
        """The attachment of a Pinocchio frame, optionally followed by a local 4x4 pose."""
        f = self.robot.model.frames[self.robot.frame_id(frame)]
        placements: list[tuple[FloatArray | None, FloatArray]] = [
            (_rotation_or_none(f.placement.rotation), _const(f.placement.translation))
        ]
        if local is not None:
            m = np.asarray(local, dtype=np.float64)
            placements.append((_rotation_or_none(m[:3, :3]), _const(m[:3, 3])))
        # An identity placement adds only signed zeros: dropping it changes no result.
        kept = tuple((r, t) for r, t in placements if r is not None or np.any(t != 0.0))
        return Attachment(int(f.parentJoint), kept)

    def axis_local(self, joint: int) -> FloatArray:
        """Axis of ``joint`` (1-based Pinocchio id) in its own frame."""
        return self._joints[joint - 1].axis_vector

    # ------------------------------------------------------------------ kinematics
    def validate(self, q: npt.ArrayLike) -> FloatArray:
        """``q`` as a float array of shape (n, nq), or raise :class:`InvalidConfiguration`."""
        arr = np.asarray(q, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != self.nq:
            raise InvalidConfiguration(
                f"configurations must have shape (n, {self.nq}) [rad]; got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise InvalidConfiguration("configurations must be finite")
        return arr

    def joint_poses(self, q: FloatArray, upto: int | None = None) -> list[Pose]:
        """World poses of the joint frames ``oMi`` for configurations ``q`` (n, nq) [rad].

        Index 0 is the fixed world frame, index ``i`` Pinocchio joint ``i``. With ``upto``,
        only joints ``1..upto`` are computed (enough for frames attached to them).
        """
        n = len(q)
        poses = [Pose(_identity(n), np.zeros((n, 3)))]
        last = len(self._joints) if upto is None else upto
        for idx, joint in enumerate(self._joints[:last]):
            rot_p: FloatArray | None = None
            if joint.parent == 0:
                t = np.empty((n, 3))
                t[:] = joint.translation
            else:
                parent = poses[joint.parent]
                rot_p = parent.rotation
                t = parent.translation + _apply_const(rot_p, joint.translation)
            poses.append(Pose(self._rotation(joint, q[:, idx], rot_p), t))
        return poses

    @staticmethod
    def _rotation(joint: _Joint, angle: FloatArray, rot_p: FloatArray | None) -> FloatArray:
        """``oMi[parent].R @ placement.R @ Rot(axis, angle)`` (no parent: the world)."""
        n = len(angle)
        # A joint held at exactly zero over the whole batch (the wrist, in the reach task)
        # rotates by the identity; skipping it changes at most the sign of a zero.
        if not np.count_nonzero(angle):
            local = joint.rotation
        else:
            c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
            if joint.axis >= 0 and joint.rotation is None:
                if rot_p is None:
                    return _aligned_rotation(joint.axis, c[:, 0], s[:, 0])
                return _rotate_columns(rot_p, joint.axis, c, s)
            base = np.eye(3) if joint.rotation is None else joint.rotation
            if joint.axis >= 0:
                local = _rotate_columns(np.broadcast_to(base, (n, 3, 3)), joint.axis, c, s)
            else:
                local = _axis_rotation(joint.axis_vector, c[:, 0], s[:, 0])
                if joint.rotation is not None:
                    local = _matmul_rows(np.broadcast_to(joint.rotation, (n, 3, 3)), local)
        if local is None:
            return _identity(n) if rot_p is None else rot_p
        if rot_p is None:
            return np.ascontiguousarray(np.broadcast_to(local, (n, 3, 3)))
        return _matmul_rows(rot_p, np.broadcast_to(local, (n, 3, 3)))

    def place(self, poses: Sequence[Pose], attachment: Attachment) -> Pose:
        """World pose of an attached frame from the joint poses of :meth:`joint_poses`."""
        pose = poses[attachment.joint]
        rotation, translation = pose.rotation, pose.translation
        for rot, t in attachment.placements:
            translation = translation + _apply_const(rotation, t)
            if rot is not None:
                rotation = _matmul_rows(rotation, np.broadcast_to(rot, rotation.shape))
        return Pose(rotation, translation)

    def hand_pose(self, q: FloatArray) -> Pose:
        """World pose of the hand frame for configurations ``q`` (n, nq) [rad]."""
        return self.place(self.joint_poses(q, upto=self._hand_joint), self.hand)

    def hand_position(self, q: npt.ArrayLike) -> FloatArray:
        """Hand positions [m], shape (n, 3), for configurations of shape (n, nq) [rad]."""
        return self.hand_pose(self.validate(q)).translation

    def link_transforms(self, q: npt.ArrayLike) -> dict[str, FloatArray]:
        """World poses (n, 4, 4) [m] of every link frame, as ``Oscar6.link_transforms``."""
        arr = self.validate(q)
        poses = self.joint_poses(arr)
        return {
            name: self.place(poses, self.frame_attachment(name)).homogeneous()
            for name in self.robot.link_names
        }

    def joint_transforms(self, q: npt.ArrayLike) -> FloatArray:
        """World poses of the joints (Pinocchio's ``oMi[1:]``), shape (n, nq, 4, 4) [m]."""
        poses = self.joint_poses(self.validate(q))[1:]
        return np.stack([p.homogeneous() for p in poses], axis=1)


def pinocchio_joint_transforms(robot: Oscar6, q: npt.ArrayLike) -> FloatArray:
    """Pinocchio's ``oMi[1:]`` for one configuration, shape (nq, 4, 4): the test reference."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, np.asarray(q, dtype=np.float64))
    return np.stack([np.array(m.homogeneous) for m in list(data.oMi)[1:]])


__all__ = ["Attachment", "ChainKinematics", "Pose", "pinocchio_joint_transforms"]
