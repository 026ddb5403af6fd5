"""A joint-space reference controller: the fewest moves the step limit allows, blind to obstacles.

It solves the target's inverse kinematics in closed form (:class:`oscar_kit.ik.ElbowArmIK`),
picks the solution needing the smallest largest joint change, and moves every controlled joint
toward it by up to the step limit per move, so it arrives in ``ceil(max |dq| / 5 deg)`` moves, the
least any controller can take. It knows the joint angles and the target's world position and
never reads the sensors. It is not a method from the paper but a yardstick: what obstacle-blind
reaching achieves under the 40-move rule from the protocol's starts
(``docs/evolution_findings.md``).
"""

from __future__ import annotations

import math

import numpy as np

from oscar_kit.controller import PRIMARY_STEP_DEG, Action, Observation
from oscar_kit.errors import check_positive
from oscar_kit.ik import ElbowArmIK
from oscar_kit.robot import Oscar6


class JointPathController:
    """Moves each controlled joint at full step toward the nearest IK solution.

    Args:
        robot: The arm (the default OSCAR-6 if omitted); it must suit :class:`ElbowArmIK`.
        step_limit_deg: Largest step of any joint per move [deg].
        tolerance_m: Stop when the hand is this close to the target [m].
    """

    name = "joint-path"

    def __init__(
        self,
        robot: Oscar6 | None = None,
        step_limit_deg: float = PRIMARY_STEP_DEG,
        tolerance_m: float = 0.005,
    ) -> None:
        check_positive(step_limit_deg=step_limit_deg, tolerance_m=tolerance_m)
        self.robot = Oscar6() if robot is None else robot
        self.ik = ElbowArmIK(self.robot)
        self.step_limit_deg = step_limit_deg
        self.step_limit_rad = math.radians(step_limit_deg)
        self.tolerance_m = tolerance_m
        self._idx = list(self.robot.controlled)

    def act(self, observation: Observation) -> Action:
        """One move toward the nearest solution, or stop at the target or if it is unreachable."""
        if observation.distance_m < self.tolerance_m:
            return Action.halt(len(self._idx))
        q = np.asarray(observation.q)[self._idx]
        goal = self.ik.nearest(observation.target, q)
        if goal is None:
            return Action.halt(len(self._idx))
        dq = np.clip(goal - q, -self.step_limit_rad, self.step_limit_rad)
        if not np.any(dq):
            return Action.halt(len(self._idx))
        return Action(dq)


__all__ = ["JointPathController"]
