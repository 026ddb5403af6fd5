"""The design §5 test protocol for networks on a rollout back-end.

Why: :func:`oscar_kit.evaluate` runs trials one by one (any controller, keeping episodes);
for networks the same protocol on the batched back-end is an order of magnitude faster, and
evolution runs evaluate every best network this way. It gives the same :class:`Report` as
``evaluate`` (``tests/test_rollout_evaluate.py`` compares them): same trials, same outcomes, same
distances. For a primary followed by a secondary, the secondary takes over where the primary
stopped or made its 40 moves, as :class:`~oscar_kit.controller.TwoStageController` does in
``evaluate`` (one task of 80 moves): a secondary that spends its 40 moves before the task's
limit is halted by that controller, which ``evaluate`` reports as ``"stopped"``, and so does
this function; at the task's limit it is ``"max_moves"`` in both.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import Mode
from oscar_kit.errors import InvalidArgument
from oscar_kit.evaluation import Report, protocol_trials, summarize_arrays
from oscar_kit.network import ControllerNetwork
from oscar_kit.reach.results import scores
from oscar_kit.reach.rules import (
    OUTCOMES,
    JointLimitRule,
    ReachRules,
    check_sensors,
    replay_rules,
)
from oscar_kit.robot import Oscar6
from oscar_kit.rollout.base import CODE_MAX_MOVES, CODE_STOPPED, RolloutBackend, TrialBatch
from oscar_kit.rollout.batched import BatchedBackend
from oscar_kit.rollout.secondary import SecondaryResult, run_secondary
from oscar_kit.scene import Scene


def _two_stage(
    backend: RolloutBackend,
    primary: ControllerNetwork,
    secondary: ControllerNetwork,
    batch: TrialBatch,
    rules: ReachRules,
    handover_within_cm: float | None = None,
) -> SecondaryResult:
    """The primary under ``rules``, then the secondary where it stopped or made its moves (the
    same rules at the secondary's step limit, its magnitudes decoded as the secondary records:
    a primary's ``full_step_at`` is its own, and a secondary that reads the primary's sensors
    at a shorter range reads them there), as :class:`~oscar_kit.controller.TwoStageController`
    runs them."""
    sensors = rules.sensors
    nearer = secondary.rules.sensors
    if nearer.shortens(sensors):
        sensors = nearer.reading_nearer(sensors)
    return run_secondary(
        backend,
        primary,
        secondary.w_in,
        secondary.w_out,
        batch,
        rules.replace(
            step_limit_deg=secondary.step_limit_deg,
            full_step_at=secondary.rules.full_step_at,
            sensors=sensors,
        ),
        primary_rules=rules,
        handover="stopped",
        handover_within_cm=handover_within_cm,
    )


def evaluate_networks(
    primary: ControllerNetwork,
    secondary: ControllerNetwork | None = None,
    *,
    mode: Mode | None = None,
    seed: int = 0,
    robot: Oscar6 | None = None,
    backend: RolloutBackend | None = None,
    max_moves: int | None = None,
    targets: npt.ArrayLike | None = None,
    joint_limits: JointLimitRule | None = None,
    rules: ReachRules | None = None,
    scenes: Sequence[Scene] | None = None,
    scene_offset: int = 0,
    handover_within_cm: float | None = None,
) -> Report:
    """The test protocol for a network (or a primary then a secondary) on ``backend``.

    ``targets`` [m], shape (n, 3), replaces the 50 test targets (as in
    :func:`~oscar_kit.evaluation.protocol_trials`), e.g. for a validation protocol on training
    targets. ``scenes`` replaces the 12 paper placements (as in :func:`oscar_kit.evaluate`,
    the same trials); they are the backend's scenes ``scene_offset`` on. The rules are the
    primary's recorded ones (:attr:`ControllerNetwork.rules`) unless ``rules`` is given;
    ``mode``, ``max_moves`` and ``joint_limits`` change single settings.
    ``handover_within_cm`` gates the secondary as
    :class:`~oscar_kit.controller.TwoStageController` does (*beyond the paper*; ``None``: no
    gate).
    """
    rules = replay_rules(primary, rules, mode, None, max_moves, joint_limits)
    started = time.perf_counter()
    robot = Oscar6() if robot is None else robot
    if backend is None:
        if scene_offset:
            raise InvalidArgument("scene_offset needs the backend whose scenes it indexes")
        backend = BatchedBackend(robot, scenes)
    trials, skipped = protocol_trials(robot, seed, targets, scenes=scenes)
    batch = TrialBatch.from_trials(trials)
    if scene_offset:
        batch = TrialBatch(batch.placement + scene_offset, batch.start_q, batch.target)
    if secondary is None:
        result = backend.run_rules(primary.w_in, primary.w_out, batch, rules)
        codes, moves, score = result.outcome, result.moves, result.score
        distance, name = result.final_distance_cm, primary.name
    else:
        # One layout for both stages, or the primary's nearer (TwoStageController's rule).
        check_sensors(secondary, rules, nearer=True)
        both = _two_stage(backend, primary, secondary, batch, rules, handover_within_cm)
        final = both.secondary
        budget = 2 * rules.max_moves
        moves = both.primary.moves + np.where(both.handed_over, final.moves, 0)
        # evaluate() runs the pair in one task of 2 * max_moves moves: a stage that spends its
        # budget before the task's limit (a secondary, or a primary the gate keeps the
        # secondary from) is halted by the controller ("stopped").
        halted = (final.outcome == CODE_MAX_MOVES) & (moves < budget)
        codes = np.where(halted, CODE_STOPPED, final.outcome)
        score = scores(both.primary.start_distance_cm / 100.0, final.final_distance_cm / 100.0)
        distance, name = final.final_distance_cm, "primary+secondary"
    return summarize_arrays(
        final_distance_cm=distance,
        outcome=[OUTCOMES[int(c)] for c in codes],
        moves=moves,
        score=score,
        placement=[t.placement for t in trials],
        controller=name,
        mode=rules.mode,
        seed=seed,
        skipped=skipped,
        wall_time_s=time.perf_counter() - started,
        joint_limits=rules.joint_limits,
    )


def two_stage_precision(
    primary: ControllerNetwork,
    secondary: ControllerNetwork,
    *,
    mode: Mode | None = None,
    seed: int = 0,
    robot: Oscar6 | None = None,
    backend: RolloutBackend | None = None,
    max_moves: int | None = None,
    targets: npt.ArrayLike | None = None,
    joint_limits: JointLimitRule | None = None,
    rules: ReachRules | None = None,
    scenes: Sequence[Scene] | None = None,
) -> dict[str, float]:
    """How precisely the secondary finishes what the primary started, on the test protocol
    (on ``scenes`` instead of the 12 paper placements if given: a ``backend`` is then one
    over those scenes).

    Returns (distances in cm, shares in %): ``n_trials``; ``pct_primary_within_10cm`` (the
    primary alone); ``mean_final_distance_cm_where_primary_within_10cm``, the primary +
    secondary's mean final distance over the trials the primary alone ended within 10 cm (the
    paper's ≈ 1 cm); and ``pct_within_1cm`` of all trials after both stages. The rules are
    chosen as :func:`evaluate_networks` chooses them.
    """
    rules = replay_rules(primary, rules, mode, None, max_moves, joint_limits)
    robot = Oscar6() if robot is None else robot
    backend = BatchedBackend(robot, scenes) if backend is None else backend
    trials, _ = protocol_trials(robot, seed, targets, scenes=scenes)
    batch = TrialBatch.from_trials(trials)
    both = _two_stage(backend, primary, secondary, batch, rules)
    near = both.primary.final_distance_cm < 10.0
    final = both.secondary.final_distance_cm
    return {
        "n_trials": float(len(trials)),
        "pct_primary_within_10cm": float(100.0 * near.mean()) if len(trials) else math.nan,
        "mean_final_distance_cm_where_primary_within_10cm": (
            float(final[near].mean()) if near.any() else math.nan
        ),
        "pct_within_1cm": float(100.0 * np.mean(final < 1.0)) if len(trials) else math.nan,
    }


__all__ = ["evaluate_networks", "two_stage_precision"]
