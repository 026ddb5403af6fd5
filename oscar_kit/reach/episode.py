"""The record of one reach trial (design §5): its path, how it ended and its score."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import Contact, Mode
from oscar_kit.controller import PRIMARY_STEP_DEG
from oscar_kit.reach.rules import (
    DEFAULT_JOINT_LIMITS,
    MAX_MOVES,
    JointLimitRule,
    Outcome,
    ReachRules,
)
from oscar_kit.world.layout import PAPER_LAYOUT, SensorLayout

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Episode:
    """The record of one trial.

    Attributes:
        q: Configurations [rad], shape (moves + 1, nq); ``q[0]`` is the start.
        hand: Hand positions [m], shape (moves + 1, 3).
        target: Target position [m].
        outcome: How the trial ended (:data:`OUTCOMES`).
        score: Fraction of the start distance covered (negative if the hand moved away).
        start_distance_cm: Hand-to-target distance at the start [cm].
        final_distance_cm: Hand-to-target distance at the end [cm].
        mode: Collision mode of the trial.
        placement: Paper placement index of the scene, if any.
        blocked_q: For ``"illegal"``/``"collision"``, the configuration the refused move would
            have reached (or the first refused intermediate one), else ``None``.
        contacts: What the refused move touched (empty unless ``"collision"``/``"illegal"``).
        robot_name: Name of the robot model.
        step_limit_deg: The task's step limit [deg].
        joint_limits: The task's joint-limit rule.
        max_moves: The task's move budget.
        sensors: The sensor layout the controller read.
        full_step_at: The magnitude activation that took the full step (1.0: the paper's).
    """

    q: FloatArray
    hand: FloatArray
    target: FloatArray
    outcome: Outcome
    score: float
    start_distance_cm: float
    final_distance_cm: float
    mode: Mode
    placement: int | None = None
    blocked_q: FloatArray | None = None
    contacts: tuple[Contact, ...] = field(default=())
    robot_name: str = "oscar6"
    step_limit_deg: float = PRIMARY_STEP_DEG
    joint_limits: JointLimitRule = DEFAULT_JOINT_LIMITS
    max_moves: int = MAX_MOVES
    sensors: SensorLayout = PAPER_LAYOUT
    full_step_at: float = 1.0

    @property
    def rules(self) -> ReachRules:
        """The rules the trial ran under."""
        return ReachRules(
            self.mode,
            self.step_limit_deg,
            self.max_moves,
            self.joint_limits,
            self.sensors,
            self.full_step_at,
        )

    @property
    def moves(self) -> int:
        """Number of moves made."""
        return len(self.q) - 1

    @property
    def collided(self) -> bool:
        """Whether the trial ended in a collision."""
        return self.outcome == "collision"


__all__ = ["Episode"]
