"""Secondary-stage trials: a fixed primary network, then each secondary network from there.

Why: the secondary stage of Hierarchical SANE (Moriarty & Miikkulainen 1996, §4.1; design §6)
evolves a 1° fine-positioning network that takes over where the evolved 5° primary network
stopped; its fitness is the score measured from where it took over. With any
:class:`~oscar_kit.rollout.base.RolloutBackend` this is two batched runs: the primary on every
trial (its result does not depend on the secondary, so callers may keep it for trials they
reuse), then the secondaries from the primary's final configurations.

Under sensor noise the two stages are one trial, as in the controller: the secondary reads the
noise stream of its pair's trial (both stages' moves) on from the primary's last observation.

By default (``handover="stopped"``), as :class:`oscar_kit.controller.TwoStageController` in an
evaluation, the secondary takes over when the primary stops or has made its moves; a primary
that ends illegal or in a collision ends the trial and the secondary does not run (its result
there is that outcome, 0 moves and score 0). With ``handover="always"``, as the evolution's
``TrialRunner``, the secondary also starts from the last legal configuration of a primary that
was refused a move. A hand-over gate (``handover_within_cm``, *beyond the paper*) keeps the
secondary out of trials the primary ended that far or farther from the target: those end where
the primary ended.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from oscar_kit.controller import PRIMARY_STEP_DEG, check_handover_gate
from oscar_kit.errors import check_choice
from oscar_kit.network import ControllerNetwork
from oscar_kit.reach.rules import ReachRules
from oscar_kit.rollout.base import (
    CODE_MAX_MOVES,
    CODE_STOPPED,
    BatchResult,
    RolloutBackend,
    TrialBatch,
    check_networks,
)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
Network = ControllerNetwork | tuple[npt.ArrayLike, npt.ArrayLike]
Handover = Literal["stopped", "always"]
HANDOVERS: tuple[Handover, ...] = ("stopped", "always")


@dataclass(frozen=True, eq=False)
class SecondaryResult:
    """The two stages of B secondary-stage trials.

    Attributes:
        primary: The primary network's trials (from the original starts).
        secondary: The secondary networks' trials, from where the primary ended; scores and
            start distances are measured from there.
        handed_over: Whether the secondary ran.
        trials: The secondary's trials (the original ones started at the primary's end).
    """

    primary: BatchResult
    secondary: BatchResult
    handed_over: BoolArray
    trials: TrialBatch


def _matrices(network: Network) -> tuple[npt.ArrayLike, npt.ArrayLike]:
    if isinstance(network, ControllerNetwork):
        return network.w_in, network.w_out
    return network


def handoff(
    backend: RolloutBackend,
    primary: Network,
    trials: TrialBatch,
    rules: ReachRules | None = None,
    *,
    handover: Handover = "stopped",
    handover_within_cm: float | None = None,
) -> tuple[BatchResult, TrialBatch, BoolArray]:
    """Run the primary on every trial under ``rules`` (the primary hand-mode rules if omitted).

    Returns:
        The primary's result, the trials started where it ended (reading on in their noise
        stream, if they carry one: :meth:`TrialBatch.continued
        <oscar_kit.rollout.base.TrialBatch.continued>`), and whether the secondary takes over
        on each (``"stopped"``: the primary stopped or made all its moves; ``"always"``: every
        trial; either only where the primary ended less than ``handover_within_cm`` from the
        target, if given).

    Raises:
        UnknownName: ``handover`` is not one of :data:`HANDOVERS`.
        InvalidArgument: ``handover_within_cm`` is not a number > 0 or ``None``.
    """
    check_choice("handover", handover, HANDOVERS)
    gate = check_handover_gate(handover_within_cm)
    w_in, w_out = _matrices(primary)
    result = backend.run_rules(w_in, w_out, trials, ReachRules() if rules is None else rules)
    over = (result.outcome == CODE_STOPPED) | (result.outcome == CODE_MAX_MOVES)
    if handover == "always":
        over = np.ones(len(trials), dtype=bool)
    over &= result.final_distance_cm < gate
    return result, trials.continued(result.final_q, result.moves), over


def run_secondary(
    backend: RolloutBackend,
    primary: Network,
    w_in: npt.ArrayLike,
    w_out: npt.ArrayLike,
    trials: TrialBatch,
    rules: ReachRules | None = None,
    *,
    primary_rules: ReachRules | None = None,
    handover: Handover = "stopped",
    handover_within_cm: float | None = None,
) -> SecondaryResult:
    """Run the fixed ``primary`` on each trial, then secondary network *i* from where it ended.

    Args:
        backend: The rollout back-end (both stages).
        primary: The primary network (a :class:`ControllerNetwork` or ``(w_in, w_out)``).
        w_in: Secondary input-to-hidden weights, (B, 16, 9) or (16, 9).
        w_out: Secondary hidden-to-output weights, (B, 7, 16) or (7, 16).
        trials: The trials.
        rules: The secondary's rules (``ReachRules.secondary()``, hand mode, if omitted).
        primary_rules: The primary's rules (``rules`` with the primary's 5° step limit if
            omitted, and a primary network's own ``full_step_at``).
        handover: ``"stopped"`` (the secondary runs where the primary stopped or made all its
            moves) or ``"always"`` (also after a refused move); see the module docstring.
        handover_within_cm: The hand-over gate [cm]: the secondary runs only where the
            primary ended less than this from the target (``None``: wherever ``handover``
            says; *beyond the paper*).
    """
    rules = ReachRules.secondary() if rules is None else rules
    if primary_rules is None:
        recorded = getattr(primary, "rules", None)
        full = recorded.full_step_at if isinstance(recorded, ReachRules) else 1.0
        primary_rules = rules.replace(step_limit_deg=PRIMARY_STEP_DEG, full_step_at=full)
    n = len(trials)
    wi, wo = check_networks(w_in, w_out, n, rules.sensors.n_inputs)
    # One trial of both stages' moves, as TwoStageController runs them: under sensor noise the
    # secondary reads on in it, the noise after the primary's moves.
    trials = trials.as_trials_of(primary_rules.max_moves + rules.max_moves)
    first, starts, over = handoff(
        backend,
        primary,
        trials,
        primary_rules,
        handover=handover,
        handover_within_cm=handover_within_cm,
    )
    rows = np.flatnonzero(over)
    part = backend.run_rules(wi[rows], wo[rows], starts.take(rows), rules)
    # Trials the primary ended: that outcome, no secondary moves, score 0 from where it ended.
    outcome = np.array(first.outcome)
    score = np.zeros(n)
    final_cm = np.array(first.final_distance_cm)
    start_cm = np.array(first.final_distance_cm)
    moves = np.zeros(n, dtype=np.int64)
    final_q = np.array(first.final_q)
    outcome[rows] = part.outcome
    score[rows] = part.score
    final_cm[rows] = part.final_distance_cm
    start_cm[rows] = part.start_distance_cm
    moves[rows] = part.moves
    final_q[rows] = part.final_q
    second = BatchResult(outcome, score, final_cm, start_cm, moves, final_q)
    return SecondaryResult(first, second, over, starts)


__all__ = [
    "HANDOVERS",
    "Handover",
    "SecondaryResult",
    "handoff",
    "run_secondary",
]
