"""Closed-form inverse kinematics of the controlled joints (base yaw, shoulder and elbow pitch).

With the wrist joints at zero, OSCAR-6's hand lies in the vertical plane of joint 1, and joints 2
and 3 form a planar two-link arm in that plane: the upper arm (shoulder to elbow, ``L1``) and the
forearm, wrist and hand (elbow to hand centre, ``L2``). With ``rho`` the signed horizontal reach
along the azimuth ``q1``,

    rho = L1 sin q2 + L2 sin(q2 + q3),    z = h + L1 cos q2 + L2 cos(q2 + q3),

and a hand position has up to four solutions: the base facing the target or turned half a turn
away (reaching over the top), each with the elbow bent either way (Craig, *Introduction to
Robotics*, §4.4). :class:`ElbowArmIK` reads ``h``, ``L1`` and ``L2`` off the robot model and
checks the closed form against Pinocchio, so a URDF with another layout is refused instead of
solved wrongly. It is what the joint-space reference controller
(:class:`baselines.JointPathController`) and the reach-ceiling analysis use.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument, UnsupportedRobot
from oscar_kit.robot import Oscar6

FloatArray = npt.NDArray[np.float64]

#: Largest disagreement with Pinocchio accepted when checking the closed form [m].
MODEL_TOLERANCE_M = 1e-9
#: A joint travel within this many steps of a whole number of steps counts as that number
#: (:meth:`ElbowArmIK.full_pace_moves`; near a straight arm the closed form is exact only
#: to about 1e-8 rad).
MOVE_TOLERANCE = 1e-6


class ElbowArmIK:
    """Closed-form IK of the controlled joints of an OSCAR-6-like arm, wrist joints at zero.

    Args:
        robot: The arm; its first controlled joint must yaw about the vertical base axis and
            the other two pitch about parallel horizontal axes, with the hand on the forearm's
            axis when the wrist is at zero (the OSCAR-6 layout of design §2).

    Raises:
        UnsupportedRobot: The arm does not have that layout (the closed form would not match
            its forward kinematics).
    """

    def __init__(self, robot: Oscar6) -> None:
        if len(robot.controlled) != 3:
            raise UnsupportedRobot(
                f"closed-form IK needs exactly 3 controlled joints, got {len(robot.controlled)}"
            )
        self.robot = robot
        self._idx = list(robot.controlled)
        zero = robot.neutral()
        robot.update(zero)
        names = [robot.joint_names[i] for i in self._idx]
        shoulder, elbow = (
            np.array(robot.data.oMi[robot.model.getJointId(n)].translation) for n in names[1:]
        )
        hand = robot.hand_position(zero)
        self.shoulder_height_m = float(shoulder[2])
        self.upper_arm_m = float(np.linalg.norm(elbow - shoulder))
        self.forearm_m = float(np.linalg.norm(hand - elbow))
        self._check_model()

    def _check_model(self) -> None:
        rng = np.random.default_rng(0)
        lo, hi = self.robot.lower[self._idx], self.robot.upper[self._idx]
        for q in rng.uniform(lo, hi, size=(16, 3)):
            error = np.linalg.norm(self.forward(q) - self.robot.hand_position(self.robot.full_q(q)))
            if not error <= MODEL_TOLERANCE_M:
                raise UnsupportedRobot(
                    f"{self.robot.name!r} is not a yaw-pitch-pitch arm with the hand on the "
                    f"forearm axis: the closed form misses its forward kinematics by {error:.3g} m "
                    f"at q = {q.tolist()}"
                )

    def forward(self, q: npt.ArrayLike) -> FloatArray:
        """Hand position [m] of controlled-joint values ``q`` [rad] by the closed form."""
        q1, q2, q3 = np.asarray(q, dtype=np.float64)
        rho = self.upper_arm_m * math.sin(q2) + self.forearm_m * math.sin(q2 + q3)
        z = self.shoulder_height_m + self.upper_arm_m * math.cos(q2)
        z += self.forearm_m * math.cos(q2 + q3)
        return np.array([rho * math.cos(q1), rho * math.sin(q1), z])

    def solutions(self, target: npt.ArrayLike) -> FloatArray:
        """Every controlled-joint solution [rad] within the joint limits, shape (k, 3), k <= 4.

        Raises:
            InvalidArgument: ``target`` is not a finite 3-vector [m].
        """
        t = np.asarray(target, dtype=np.float64)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise InvalidArgument(
                f"target must be a finite position of shape (3,) [m], got {target!r}"
            )
        l1, l2 = self.upper_arm_m, self.forearm_m
        radius = math.hypot(t[0], t[1])
        azimuth = math.atan2(t[1], t[0])
        height = t[2] - self.shoulder_height_m
        lo, hi = self.robot.lower[self._idx], self.robot.upper[self._idx]
        found = []
        # Facing the target (rho > 0), or turned half a turn either way and reaching back.
        for q1, rho in (
            (azimuth, radius),
            (azimuth + math.pi, -radius),
            (azimuth - math.pi, -radius),
        ):
            cos_q3 = (rho**2 + height**2 - l1**2 - l2**2) / (2.0 * l1 * l2)
            if abs(cos_q3) > 1.0:
                continue
            for bend in (1.0, -1.0):
                q3 = bend * math.acos(cos_q3)
                q2 = math.atan2(rho, height) - math.atan2(l2 * math.sin(q3), l1 + l2 * math.cos(q3))
                q2 = math.remainder(q2, 2.0 * math.pi)  # the difference of two angles: wrap it
                q = np.array([q1, q2, q3])
                if np.all(q >= lo) and np.all(q <= hi):
                    found.append(q)
        return np.array(found).reshape(-1, 3)

    def nearest(self, target: npt.ArrayLike, q: npt.ArrayLike) -> FloatArray | None:
        """The solution closest to controlled-joint values ``q`` [rad] in the largest joint
        change (the fewest equal-step moves), or ``None`` if the target is out of reach."""
        sols = self.solutions(target)
        if not len(sols):
            return None
        here = np.asarray(q, dtype=np.float64)
        return np.array(sols[int(np.argmin(np.max(np.abs(sols - here), axis=1)))])

    def full_pace_moves(self, target: npt.ArrayLike, q: npt.ArrayLike, step_rad: float) -> int:
        """The fewest moves of at most ``step_rad`` per joint from controlled-joint values
        ``q`` [rad] to a solution of ``target`` [m]: ``ceil(max_j |q*_j - q_j| / step_rad)``
        with ``q*`` the :meth:`nearest` solution, every joint moving at the full step toward
        it. Obstacles and the floor are ignored: it is the move budget a trial needs at
        least, not a path.

        Raises:
            InvalidArgument: ``step_rad`` is not a finite number > 0, or ``target`` is out of
                reach within the joint limits.
        """
        step = float(step_rad)
        if not (math.isfinite(step) and step > 0.0):
            raise InvalidArgument(f"step_rad must be a finite number > 0 [rad], got {step_rad!r}")
        goal = self.nearest(target, q)
        if goal is None:
            raise InvalidArgument(
                f"target {np.asarray(target).tolist()} [m] is out of reach within the joint "
                "limits; a trial's target must be reachable"
            )
        travel = float(np.max(np.abs(goal - np.asarray(q, dtype=np.float64))))
        # A travel a rounding error past a whole number of steps takes no extra move.
        return math.ceil(travel / step - MOVE_TOLERANCE)


__all__ = ["MODEL_TOLERANCE_M", "MOVE_TOLERANCE", "ElbowArmIK"]
