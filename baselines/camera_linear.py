"""An observation-only reference controller: a fixed linear map from the camera-frame offset.

The evolved networks see only the 9 paper inputs: the capped target offset in the camera frame
and six proximity sensors; no joint angles. This controller uses the first three of those inputs
alone: one fixed matrix ``G``, the inverse of the camera-frame hand Jacobian at a nominal pose
(elbow bent 90 deg, shoulder 45 deg forward), maps the offset to joint steps,

    dq = clip(gain * G e_camera, -step, +step),

which is resolved-rate control (Whitney 1969, "Resolved motion rate control of manipulators and
human prostheses") frozen at one pose. In the camera frame the base joint always moves the hand
sideways and the elbow always across the forearm, so one matrix serves much of the reach
space; what it cannot know are the joint limits and the elbow's bend. It never reads the
sensors. It is a yardstick for what a memoryless controller of the network's inputs can do
without learning (``docs/evolution_findings.md``), not a method from the paper.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from oscar_kit.controller import PRIMARY_STEP_DEG, Action, Observation
from oscar_kit.errors import InvalidArgument, check_positive
from oscar_kit.robot import Oscar6

#: The nominal pose of the map: joints 1-3 [deg].
NOMINAL_POSE_DEG = (0.0, 45.0, 90.0)


class CameraLinearController:
    """Joint steps from the capped camera-frame target offset by one fixed matrix.

    Args:
        robot: The arm (the default OSCAR-6 if omitted).
        gain: Multiplies the resolved-rate step [1].
        step_limit_deg: Largest step of any joint per move [deg].
        tolerance_m: Stop when the (capped) offset is shorter than this [m].
        nominal_pose_deg: Controlled-joint values of the pose whose Jacobian is inverted [deg].
    """

    name = "camera-linear"

    def __init__(
        self,
        robot: Oscar6 | None = None,
        gain: float = 1.0,
        step_limit_deg: float = PRIMARY_STEP_DEG,
        tolerance_m: float = 0.005,
        nominal_pose_deg: npt.ArrayLike = NOMINAL_POSE_DEG,
    ) -> None:
        check_positive(gain=gain, step_limit_deg=step_limit_deg, tolerance_m=tolerance_m)
        self.robot = Oscar6() if robot is None else robot
        idx = list(self.robot.controlled)
        pose = np.radians(np.asarray(nominal_pose_deg, dtype=np.float64))
        if pose.shape != (len(idx),) or not np.all(np.isfinite(pose)):
            raise InvalidArgument(
                f"nominal_pose_deg must be {len(idx)} finite angles [deg], got {nominal_pose_deg!r}"
            )
        q = self.robot.full_q(pose)
        jac_camera = self.robot.camera_rotation(q).T @ self.robot.hand_jacobian(q)[:, idx]
        if np.linalg.cond(jac_camera) > 1e6:
            raise InvalidArgument(f"the nominal pose {nominal_pose_deg!r} deg is singular")
        #: The map from camera-frame offset [m] to joint steps [rad].
        self.matrix = np.linalg.inv(jac_camera)
        self.gain = gain
        self.step_limit_deg = step_limit_deg
        self.step_limit_rad = math.radians(step_limit_deg)
        self.tolerance_m = tolerance_m
        self._n = len(idx)

    def act(self, observation: Observation) -> Action:
        """One move from the capped camera-frame offset, or stop when it is small."""
        offset_m = observation.offset_cm / 100.0
        if float(np.linalg.norm(offset_m)) < self.tolerance_m:
            return Action.halt(self._n)
        step = self.gain * self.matrix @ offset_m
        return Action(np.clip(step, -self.step_limit_rad, self.step_limit_rad))


__all__ = ["NOMINAL_POSE_DEG", "CameraLinearController"]
