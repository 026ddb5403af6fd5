"""The rollout back-end interface: a batch of trials in, one result per trial out.

Why: evolution evaluates ~200 networks per generation on one trial each, plus the generation's
best on the 50 test trials; whether those run one by one (:class:`SerialBackend`), in lock-step
numpy (:class:`BatchedBackend`) or on other processes is an implementation detail behind one
small interface, as Pinocchio's viewers share ``display(q)``. A back-end runs the
reach task of design §5 (:meth:`oscar_kit.ReachTask.rollout`) for B trials at once, network *i*
on trial *i*, and every back-end returns the same numbers for the same trials.

Networks arrive as the weight matrices of :func:`oscar_kit.network.decode_neurons`; one network
of shape (16, 9) / (7, 16) is used for every trial.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from oscar_kit.controller import N_INPUTS
from oscar_kit.errors import InvalidArgument
from oscar_kit.evaluation import Trial
from oscar_kit.network import N_HIDDEN, N_OUTPUTS
from oscar_kit.reach.results import BatchResult, Index, positions, readonly
from oscar_kit.reach.rules import (
    CODE_COLLISION,
    CODE_ILLEGAL,
    CODE_MAX_MOVES,
    CODE_STOPPED,
    ReachRules,
    as_rules,
)
from oscar_kit.world.layout import NoiseStream

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: The settings of one :meth:`RolloutBackend.run` call: the trial rules (the name before the
#: rules became one value of the reach layer).
RunSettings = ReachRules


@dataclass(frozen=True, eq=False)
class TrialBatch:
    """B trials of the reach task.

    Attributes:
        placement: Scene index of each trial (the paper placement 0..11 for the default
            scenes), shape (B,).
        start_q: Start configurations [rad], shape (B, nq).
        target: Targets [m], shape (B, 3).
        noise: The sensor noise the trials continue (``None``: each reads its own, from its
            start): a secondary stage reads on in its pair's trial (:meth:`continued`).

    Raises:
        InvalidArgument: Shapes disagree, or values are not finite integers / numbers.
    """

    placement: IntArray
    start_q: FloatArray
    target: FloatArray
    noise: NoiseStream | None = None

    def __post_init__(self) -> None:
        placement = np.asarray(self.placement)
        start_q = np.asarray(self.start_q, dtype=np.float64)
        target = np.asarray(self.target, dtype=np.float64)
        if placement.ndim != 1 or (
            placement.size and not np.issubdtype(placement.dtype, np.integer)
        ):
            raise InvalidArgument(
                f"placement must be a 1-D array of integers, got shape {placement.shape} "
                f"and dtype {placement.dtype}"
            )
        b = len(placement)
        if start_q.ndim != 2 or len(start_q) != b:
            raise InvalidArgument(f"start_q must have shape ({b}, nq) [rad], got {start_q.shape}")
        if target.shape != (b, 3):
            raise InvalidArgument(f"target must have shape ({b}, 3) [m], got {target.shape}")
        if not (np.all(np.isfinite(start_q)) and np.all(np.isfinite(target))):
            raise InvalidArgument("start_q and target must be finite")
        if self.noise is not None and (
            len(self.noise) != b or self.noise.start_q.shape != start_q.shape
        ):
            raise InvalidArgument(
                f"noise must be the stream of {b} trials of {start_q.shape[1]} joints, got "
                f"{len(self.noise)} of {self.noise.start_q.shape[1]}"
            )
        object.__setattr__(self, "placement", readonly(placement.astype(np.int64)))
        object.__setattr__(self, "start_q", readonly(start_q))
        object.__setattr__(self, "target", readonly(target))

    def __len__(self) -> int:
        return len(self.placement)

    @classmethod
    def from_trials(cls, trials: Sequence[Trial]) -> TrialBatch:
        """The batch of protocol trials (:func:`oscar_kit.evaluation.protocol_trials`)."""
        if not trials:
            return cls(np.zeros(0, np.int64), np.zeros((0, 6)), np.zeros((0, 3)))
        return cls(
            np.array([t.placement for t in trials], dtype=np.int64),
            np.array([t.start_q for t in trials]),
            np.array([t.target for t in trials]),
        )

    @classmethod
    def concatenate(cls, batches: Sequence[TrialBatch]) -> TrialBatch:
        """One batch of all trials of ``batches``, in order."""
        if not batches:
            raise InvalidArgument("concatenate needs at least one batch")
        noisy = [b.noise is not None for b in batches]
        if any(noisy) and not all(noisy):
            raise InvalidArgument(
                "concatenate: either every batch continues a noise stream or none"
            )
        return cls(
            np.concatenate([b.placement for b in batches]),
            np.concatenate([b.start_q for b in batches]),
            np.concatenate([b.target for b in batches]),
            NoiseStream.concatenate([b.noise for b in batches if b.noise is not None])
            if all(noisy)
            else None,
        )

    def take(self, indices: Index) -> TrialBatch:
        """The trials at ``indices`` (integer indices, a boolean mask or a slice)."""
        idx = positions(indices, len(self))
        noise = None if self.noise is None else self.noise.take(idx)
        return TrialBatch(self.placement[idx], self.start_q[idx], self.target[idx], noise)

    def repeat(self, times: int) -> TrialBatch:
        """Each trial ``times`` times in a row (one trial for several networks)."""
        return self.take(np.repeat(np.arange(len(self)), times))

    def with_start(self, start_q: npt.ArrayLike) -> TrialBatch:
        """The same trials started from ``start_q`` (B, nq) [rad] (their noise as it was)."""
        start = np.asarray(start_q, dtype=np.float64)
        return TrialBatch(self.placement, start, self.target, self.noise)

    def as_trials_of(self, moves: int) -> TrialBatch:
        """These trials reading the noise of trials of ``moves`` moves (from their start,
        unless they already continue a stream): the primary stage of a pair, whose trial
        :class:`~oscar_kit.controller.TwoStageController` runs with both stages' moves."""
        if self.noise is not None:
            return self
        return TrialBatch(
            self.placement, self.start_q, self.target, NoiseStream.own(self.start_q, moves)
        )

    def continued(self, start_q: npt.ArrayLike, moves: npt.ArrayLike) -> TrialBatch:
        """The same trials continued from ``start_q`` (B, nq) [rad] after ``moves`` (B,) moves:
        started there, each reading the rest of its noise stream (a secondary stage after its
        primary). Trials without a stream start their own there (:meth:`with_start`)."""
        if self.noise is None:
            return self.with_start(start_q)
        start = np.asarray(start_q, dtype=np.float64)
        return TrialBatch(self.placement, start, self.target, self.noise.advanced(moves))


def check_networks(
    w_in: npt.ArrayLike, w_out: npt.ArrayLike, n: int, n_inputs: int = N_INPUTS
) -> tuple[FloatArray, FloatArray]:
    """Network weights as arrays of shape (n, 16, n_inputs) and (n, 7, 16).

    A single network, (16, n_inputs) and (7, 16), is repeated for every trial. ``n_inputs`` is
    the rules' sensor layout's (``rules.sensors.n_inputs``: 9 for the paper's).

    Raises:
        InvalidArgument: Wrong shapes (e.g. a network of another sensor layout) or non-finite
            weights.
    """
    a = np.asarray(w_in, dtype=np.float64)
    b = np.asarray(w_out, dtype=np.float64)
    if a.shape == (N_HIDDEN, n_inputs):
        a = np.broadcast_to(a, (n, N_HIDDEN, n_inputs))
    if b.shape == (N_OUTPUTS, N_HIDDEN):
        b = np.broadcast_to(b, (n, N_OUTPUTS, N_HIDDEN))
    if a.shape != (n, N_HIDDEN, n_inputs) or b.shape != (n, N_OUTPUTS, N_HIDDEN):
        hint = ""
        if a.ndim >= 2 and a.shape[-1] != n_inputs:
            hint = (
                f" (networks with {a.shape[-1]} inputs do not read this sensor layout's "
                f"{n_inputs}: run them under the layout they were evolved with)"
            )
        raise InvalidArgument(
            f"w_in must have shape ({n}, {N_HIDDEN}, {n_inputs}) or ({N_HIDDEN}, {n_inputs}) "
            f"and w_out ({n}, {N_OUTPUTS}, {N_HIDDEN}) or ({N_OUTPUTS}, {N_HIDDEN}), one "
            f"network per trial; got {a.shape} and {b.shape}{hint}"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InvalidArgument("network weights must be finite")
    return np.ascontiguousarray(a), np.ascontiguousarray(b)


class RolloutBackend(ABC):
    """Runs reach-task trials; every back-end gives the serial rollout's results."""

    #: Registry name of the back-end.
    name: ClassVar[str]

    def close(self) -> None:  # noqa: B027  (an intentional no-op default, not abstract)
        """Release workers or other resources (nothing to release by default)."""

    def __enter__(self) -> RolloutBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @abstractmethod
    def run_rules(
        self, w_in: npt.ArrayLike, w_out: npt.ArrayLike, trials: TrialBatch, rules: ReachRules
    ) -> BatchResult:
        """Run network *i* on trial *i* for every trial of ``trials`` under ``rules``.

        Args:
            w_in: Input-to-hidden weights, (B, 16, 9), or (16, 9) for one network on every
                trial.
            w_out: Hidden-to-output weights, (B, 7, 16) or (7, 16).
            trials: The trials.
            rules: The trial rules (mode, stage step limit, moves, joint-limit rule).

        Raises:
            InvalidArgument: Malformed weights or trials.
            InvalidConfiguration: A start configuration is out of limits or in contact.
        """

    def run(
        self,
        w_in: npt.ArrayLike,
        w_out: npt.ArrayLike,
        trials: TrialBatch,
        rules: ReachRules | None = None,
        *,
        mode: str | None = None,
        step_limit_deg: float | None = None,
        max_moves: int | None = None,
        joint_limits: str | None = None,
    ) -> BatchResult:
        """Run network *i* on trial *i* for every trial of ``trials``.

        The rules are one :class:`~oscar_kit.reach.rules.ReachRules` value (the primary
        hand-mode rules if omitted); the keywords change single settings of it (``mode``,
        ``step_limit_deg``, ``max_moves``, ``joint_limits``), as the signature before the rules
        became one value took them.
        """
        checked = as_rules(rules, mode, step_limit_deg, max_moves, joint_limits)
        return self.run_rules(w_in, w_out, trials, checked)


__all__ = [
    "CODE_COLLISION",
    "CODE_ILLEGAL",
    "CODE_MAX_MOVES",
    "CODE_STOPPED",
    "BatchResult",
    "Index",
    "RolloutBackend",
    "RunSettings",
    "TrialBatch",
    "check_networks",
]
