"""The reach task as batched rules: what a trial is, how it runs and what it scores.

* :mod:`~oscar_kit.reach.rules`: :class:`ReachRules`, the trial rules as one value, with the
  outcome names and codes;
* :mod:`~oscar_kit.reach.engine`: :class:`~oscar_kit.reach.engine.Lockstep`, the move loop for
  a batch of trials (the one implementation of a move);
* :mod:`~oscar_kit.reach.episode` and :mod:`~oscar_kit.reach.results`: what a trial or a batch
  ends with, and the score.

The per-arm task (:class:`oscar_kit.ReachTask`) and the back-ends of :mod:`oscar_kit.rollout`
are views over these. The world they move in is :mod:`oscar_kit.world`.
"""

from oscar_kit.reach.rules import (
    DEFAULT_JOINT_LIMITS,
    JOINT_LIMIT_RULES,
    MAX_MOVES,
    OUTCOMES,
    JointLimitRule,
    Outcome,
    ReachRules,
    as_rules,
    check_joint_limits,
)

__all__ = [
    "DEFAULT_JOINT_LIMITS",
    "JOINT_LIMIT_RULES",
    "MAX_MOVES",
    "OUTCOMES",
    "JointLimitRule",
    "Outcome",
    "ReachRules",
    "as_rules",
    "check_joint_limits",
]
