"""The rules of a reach trial as one value (design §3, §5).

A trial's rules are six settings: which parts of the arm may not touch anything (the collision
``mode``), the largest step of a controlled joint per move (the stage: 5° primary, 1°
secondary), the number of moves, what happens at a joint limit, the sensors the controller
reads (a :class:`~oscar_kit.world.layout.SensorLayout`; the paper's six hand sensors by
default) and, for networks, the activation of a magnitude unit that takes the full step (the
paper's 1.0 by default). :class:`ReachRules` holds them, validated, frozen and hashable, so
that one value passes from a task to the back-ends, the evaluation, evolution, the env, the
viewer and the files, and a network replays under the rules it was evolved with
(:meth:`ReachRules.from_dict` reads them back from its metadata).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from oscar_kit.collision import Mode, check_mode
from oscar_kit.controller import PRIMARY_STEP_DEG, SECONDARY_STEP_DEG
from oscar_kit.errors import InvalidArgument, check_choice
from oscar_kit.world.layout import PAPER_LAYOUT, SensorLayout, get_layout

Outcome = Literal["stopped", "illegal", "collision", "max_moves"]
JointLimitRule = Literal["end", "saturate"]
#: The joint-limit rules: ``"saturate"`` (the default: joints stop at their limits) and
#: ``"end"`` (the strict reading: a move past a limit is illegal and ends the trial).
JOINT_LIMIT_RULES: tuple[JointLimitRule, ...] = ("end", "saturate")
#: The rule in force unless a caller, a network's metadata or an episode file says otherwise.
DEFAULT_JOINT_LIMITS: JointLimitRule = "saturate"
#: How a trial can end, in the order of the outcome codes of the batched results.
OUTCOMES: tuple[Outcome, ...] = ("stopped", "illegal", "collision", "max_moves")
#: Outcome codes (indices into :data:`OUTCOMES`).
CODE_STOPPED = OUTCOMES.index("stopped")
CODE_ILLEGAL = OUTCOMES.index("illegal")
CODE_COLLISION = OUTCOMES.index("collision")
CODE_MAX_MOVES = OUTCOMES.index("max_moves")
#: Moves per trial (paper §5.1).
MAX_MOVES = 40
#: Step limit of each stage [deg].
STAGES: dict[str, float] = {"primary": PRIMARY_STEP_DEG, "secondary": SECONDARY_STEP_DEG}


def check_joint_limits(rule: object) -> JointLimitRule:
    """Return ``rule`` if it is in :data:`JOINT_LIMIT_RULES`; else raise :class:`UnknownName`."""
    check_choice("joint-limit rule", rule, JOINT_LIMIT_RULES)
    return rule  # type: ignore[return-value]


def check_full_step_at(value: object) -> float:
    """``value`` as a float if it is a number in (0, 1]; else raise :class:`InvalidArgument`."""
    ok = isinstance(value, int | float | np.floating) and not isinstance(value, bool)
    if not ok or not (0.0 < float(value) <= 1.0):  # type: ignore[arg-type]
        raise InvalidArgument(
            f"full_step_at must be a number in (0, 1] (the magnitude activation that takes "
            f"the full step; 1.0 is the paper's), got {value!r}"
        )
    return float(value)  # type: ignore[arg-type]


@dataclass(frozen=True)
class ReachRules:
    """The rules of a reach trial.

    Attributes:
        mode: Collision mode: ``"hand"`` (the paper: only the hand may not touch an obstacle)
            or ``"full_arm"`` (no link may touch an obstacle or another link).
        step_limit_deg: Largest step of a controlled joint per move [deg] (5 primary, 1
            secondary).
        max_moves: Largest number of moves per trial.
        joint_limits: ``"saturate"`` (default: a joint that a move would take past its limit
            stops there and the trial goes on) or ``"end"`` (such a move is illegal).
        sensors: The sensor layout the controller reads (a layout, its name in
            :data:`~oscar_kit.world.layout.LAYOUTS`, or its dict): ``"paper"`` by default.
        full_step_at: How a network's magnitude unit (a sigmoid, in [0, 1]) becomes a step:
            ``min(1, magnitude / full_step_at)`` of the step limit. 1.0 (the default) is the
            paper's normalisation, under which a sigmoid never quite takes the full step;
            below 1 the full step is reached at that activation (*beyond the paper*). Only the
            networks' action decoding reads it.

    Raises:
        InvalidArgument: A setting is not valid (the message says what is).
        UnknownName: ``mode`` or ``joint_limits`` is not one of the names listed.
    """

    mode: Mode = "hand"
    step_limit_deg: float = PRIMARY_STEP_DEG
    max_moves: int = MAX_MOVES
    joint_limits: JointLimitRule = DEFAULT_JOINT_LIMITS
    sensors: SensorLayout = PAPER_LAYOUT
    full_step_at: float = 1.0

    def __post_init__(self) -> None:
        check_mode(self.mode)
        object.__setattr__(self, "sensors", get_layout(self.sensors))
        check_joint_limits(self.joint_limits)
        moves = self.max_moves
        if isinstance(moves, bool) or not isinstance(moves, int | np.integer) or moves < 1:
            raise InvalidArgument(f"max_moves must be a positive integer, got {moves!r}")
        limit = self.step_limit_deg
        if isinstance(limit, bool) or not isinstance(limit, int | float | np.floating):
            raise InvalidArgument(f"step_limit_deg must be a number > 0 [deg], got {limit!r}")
        if not (math.isfinite(float(limit)) and float(limit) > 0.0):
            raise InvalidArgument(f"step_limit_deg must be > 0 [deg], got {limit!r}")
        object.__setattr__(self, "max_moves", int(moves))
        object.__setattr__(self, "step_limit_deg", float(limit))
        object.__setattr__(self, "full_step_at", check_full_step_at(self.full_step_at))

    # ------------------------------------------------------------------ presets
    @classmethod
    def primary(cls, mode: Mode = "hand", **changes: Any) -> ReachRules:
        """The primary stage's rules (5° steps, 40 moves) in ``mode``."""
        return cls(mode, PRIMARY_STEP_DEG, **changes)

    @classmethod
    def secondary(cls, mode: Mode = "hand", **changes: Any) -> ReachRules:
        """The secondary stage's rules (1° steps, 40 moves) in ``mode``."""
        return cls(mode, SECONDARY_STEP_DEG, **changes)

    @classmethod
    def for_stage(cls, stage: str, mode: Mode = "hand", **changes: Any) -> ReachRules:
        """The rules of ``stage`` (``"primary"`` or ``"secondary"``) in ``mode``."""
        check_choice("stage", stage, tuple(STAGES))
        return cls(mode, STAGES[stage], **changes)

    # ------------------------------------------------------------------ derived
    @property
    def step_limit_rad(self) -> float:
        """The step limit [rad]."""
        return math.radians(self.step_limit_deg)

    @property
    def saturate(self) -> bool:
        """Whether joints stop at their limits (rather than a move past one being illegal)."""
        return self.joint_limits == "saturate"

    @property
    def stage(self) -> str | None:
        """The stage whose step limit this is, or ``None`` for another limit."""
        return next((s for s, deg in STAGES.items() if deg == self.step_limit_deg), None)

    def replace(self, **changes: Any) -> ReachRules:
        """These rules with some settings changed (validated again)."""
        return replace(self, **changes)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        """The rules as a JSON-ready dict (:meth:`from_dict` reads it back). ``full_step_at``
        is written only where it is not the paper's 1.0, so files of paper-decoded networks
        read as before."""
        out: dict[str, Any] = {
            "mode": self.mode,
            "step_limit_deg": self.step_limit_deg,
            "max_moves": self.max_moves,
            "joint_limits": self.joint_limits,
            "sensors": self.sensors.to_dict(),
        }
        if self.full_step_at != 1.0:
            out["full_step_at"] = self.full_step_at
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], **defaults: Any) -> ReachRules:
        """Rules from a dict such as network or episode metadata.

        Keys that are not settings are ignored; a setting missing from ``data`` comes from
        ``defaults``, else from the class defaults.
        """
        known = {"mode", "step_limit_deg", "max_moves", "joint_limits", "sensors", "full_step_at"}
        unknown = set(defaults) - known
        if unknown:
            raise InvalidArgument(
                f"unknown rule settings {sorted(unknown)}; valid: {sorted(known)}"
            )
        values = {**defaults, **{k: data[k] for k in known if data.get(k) is not None}}
        return cls(**values)


def as_rules(
    rules: ReachRules | None = None,
    mode: str | None = None,
    step_limit_deg: float | None = None,
    max_moves: int | None = None,
    joint_limits: str | None = None,
) -> ReachRules:
    """One :class:`ReachRules` from either a rules value or the separate settings.

    The separate keywords are what the per-setting signatures took before the rules became one
    value, in the order ``mode, step_limit_deg, max_moves, joint_limits``; they override the
    matching fields of ``rules`` (or of the primary hand-mode defaults).
    """
    base = ReachRules() if rules is None else rules
    if not isinstance(base, ReachRules):
        raise InvalidArgument(f"rules must be an oscar_kit.ReachRules, got {type(base).__name__}")
    changes = {
        k: v
        for k, v in (
            ("mode", mode),
            ("step_limit_deg", step_limit_deg),
            ("max_moves", max_moves),
            ("joint_limits", joint_limits),
        )
        if v is not None
    }
    return base.replace(**changes) if changes else base


def replay_rules(
    controller: object,
    rules: ReachRules | None = None,
    mode: str | None = None,
    step_limit_deg: float | None = None,
    max_moves: int | None = None,
    joint_limits: str | None = None,
) -> ReachRules:
    """The rules to run ``controller`` under.

    ``rules`` if given; else the rules the controller records (an evolved network's
    :attr:`~oscar_kit.network.ControllerNetwork.rules`, the ones it was evolved under); else
    the defaults with the controller's ``step_limit_deg`` and ``joint_limits`` where it has
    them. The settings after ``rules`` (as :func:`as_rules` takes them) then change single
    fields.
    """
    if rules is None:
        recorded = getattr(controller, "rules", None)
        if isinstance(recorded, ReachRules):
            rules = recorded
        else:
            limit = getattr(controller, "step_limit_deg", None)
            rule = getattr(controller, "joint_limits", None)
            rules = ReachRules(
                step_limit_deg=PRIMARY_STEP_DEG if limit is None else float(limit),
                joint_limits=DEFAULT_JOINT_LIMITS if rule is None else check_joint_limits(rule),
            )
    return as_rules(rules, mode, step_limit_deg, max_moves, joint_limits)


def same_sensors(a: SensorLayout, b: SensorLayout) -> bool:
    """Whether two layouts give the same readings: the same sites, range and reading (their
    names and noise aside)."""
    a, b = a.without_noise(), b.without_noise()
    return (a.sites, a.range_m, a.reading) == (b.sites, b.range_m, b.reading)


def check_sensors(controller: object, rules: ReachRules, *, nearer: bool = False) -> None:
    """Raise :class:`InvalidArgument` if ``controller`` records a sensor layout (an evolved
    network) other than the one ``rules`` give it: a network reads the inputs it was evolved
    on, no others. With ``nearer``, its layout may also be that one read at a shorter range
    (:meth:`~oscar_kit.world.layout.SensorLayout.shortens`: a secondary behind a primary)."""
    recorded = getattr(controller, "rules", None)
    if not isinstance(recorded, ReachRules):
        return
    mine, theirs = recorded.sensors, rules.sensors
    if nearer and mine.shortens(theirs):
        return
    if not same_sensors(mine, theirs):
        raise InvalidArgument(
            f"the network reads sensor layout {mine.name!r} ({mine.n_inputs} inputs), not "
            f"{theirs.name!r} ({theirs.n_inputs} inputs): run it under the layout it was "
            f"evolved with (its rules)"
        )


__all__ = [
    "CODE_COLLISION",
    "CODE_ILLEGAL",
    "CODE_MAX_MOVES",
    "CODE_STOPPED",
    "DEFAULT_JOINT_LIMITS",
    "JOINT_LIMIT_RULES",
    "MAX_MOVES",
    "OUTCOMES",
    "STAGES",
    "JointLimitRule",
    "Outcome",
    "ReachRules",
    "as_rules",
    "check_joint_limits",
    "check_sensors",
    "replay_rules",
]
