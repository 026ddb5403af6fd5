"""The lock-step back-end: B networks drive B trials of the move loop at once.

Why: evolution makes ~1.5 million arm moves per primary run (design §6) and a trial run alone
spends most of each move in Python overhead. Here the move loop of
:class:`~oscar_kit.reach.engine.Lockstep` runs every trial still running as one batch, and one
:func:`oscar_kit.network.forward` call (which broadcasts over the batch) decides all their moves,
decoded as :func:`oscar_kit.controller.decode_actions`. Finished trials leave the batch.

Every step is computed row by row, so a trial's result does not depend on which other trials
share its batch, and equals what :meth:`oscar_kit.ReachTask.rollout` (the same loop, a batch of
one) gives for the same network. Large batches run in chunks of ``chunk_size`` trials to bound
memory; the chunking does not change any result.

Where the move is compiled the networks are too, by default (``fused=True``): in hand mode each
whole trial runs in one compiled loop; in full-arm mode the lock-step loop stays, with each
step's sensors, forward passes and action rule in one compiled call
(:meth:`~oscar_kit.world.compiled.ArmKernel.decide`) before the compiled move. The compiled
forward pass sums each unit's inputs in order with its own logistic, so it equals
:func:`~oscar_kit.network.forward` to rounding (a few units in the last place), not bit for
bit; every outcome and move count of the test corpora is identical (``tests/corpus.py``).
``fused=False`` keeps numpy's forward pass: equal to the serial back-end bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import Mode
from oscar_kit.controller import decode_actions
from oscar_kit.errors import ControllerError, InvalidArgument
from oscar_kit.network import forward
from oscar_kit.reach.engine import Lockstep
from oscar_kit.reach.results import BatchResult, empty_result
from oscar_kit.reach.rules import ReachRules
from oscar_kit.robot import Oscar6
from oscar_kit.rollout.base import RolloutBackend, TrialBatch, check_networks
from oscar_kit.scene import Scene, paper_scenes
from oscar_kit.world.compiled import HandKernel
from oscar_kit.world.contacts import BatchContacts, check_scene_index
from oscar_kit.world.model import KernelChoice, World
from oscar_kit.world.motion import MoveChecker

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Default number of trials run in lock-step at once.
DEFAULT_CHUNK = 1024


def run_networks(
    trials: Lockstep, w_in: FloatArray, w_out: FloatArray, *, fused: bool = False
) -> BatchResult:
    """Run every trial of ``trials`` to its end, trial *i* moved by network *i*.

    Args:
        trials: The trials, at their start.
        w_in: Input-to-hidden weights, (B, 16, 9).
        w_out: Hidden-to-output weights, (B, 7, 16).
        fused: Run the networks compiled where the move is (hand mode: whole trials in one
            compiled loop; full arm: compiled decisions in the lock-step loop); equal up to
            the forward pass's rounding, see the module.

    Raises:
        ControllerError: A network's outputs are not finite.
    """
    if fused and trials.finish_with_networks(w_in, w_out):
        return trials.result()
    step_rad = trials.rules.step_limit_rad
    # The networks of the running trials, compacted as trials end (not at every end: a
    # compaction copies the weights, so it waits until a quarter of the rows are done).
    held, w1, w2 = np.arange(len(w_in)), w_in, w_out
    while trials.running:
        seen = trials.inputs()
        rows = seen.trial
        if len(rows) != len(held):
            at = np.searchsorted(held, rows)
            if len(rows) < 0.75 * len(held):
                held, w1, w2 = rows, w1[at], w2[at]
                out = forward(w1, w2, seen.vector)
            else:  # the ended rows' inputs are zeros; their outputs are dropped
                x = np.zeros((len(held), seen.vector.shape[1]))
                x[at] = seen.vector
                out = forward(w1, w2, x)[at]
        else:
            out = forward(w1, w2, seen.vector)
        if not np.all(np.isfinite(out)):
            bad = int(np.flatnonzero(~np.isfinite(out).all(axis=1))[0])
            raise ControllerError(
                f"trial {int(trials.trial_ids[rows[bad]])}: network outputs must be finite, got "
                f"{out[bad].tolist()}",
                out[bad],
            )
        stop, dq = decode_actions(out, step_rad, trials.rules.full_step_at)
        trials.step(stop, dq)
    return trials.result()


class BatchedBackend(RolloutBackend):
    """All trials of a batch in lock-step with vectorised kinematics, sensors and contacts.

    Args:
        robot: The arm (the default OSCAR-6 if omitted).
        scenes: Scenes indexed by ``TrialBatch.placement`` (the 12 paper scenes if omitted).
        chunk_size: Largest number of trials in one lock-step batch.
        kernel: The move implementation (:class:`~oscar_kit.world.model.World`): ``"auto"``
            (compiled in hand mode where it applies), ``"numpy"`` or ``"compiled"``.
        fused: Where the move is compiled, compile the networks too (the default; equal to
            the step loop up to the rounding of the forward pass, see the module): in hand
            mode each whole trial in one compiled loop with the move; in full-arm mode each
            lock-step step's sensors, forward passes and action rule in one compiled call.
            ``False``: the step loop with numpy's forward pass, equal to the serial back-end
            bit for bit.
    """

    name = "batched"

    def __init__(
        self,
        robot: Oscar6 | None = None,
        scenes: Sequence[Scene] | None = None,
        *,
        chunk_size: int = DEFAULT_CHUNK,
        kernel: KernelChoice = "auto",
        fused: bool = True,
    ) -> None:
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise InvalidArgument(f"chunk_size must be a positive integer, got {chunk_size!r}")
        self.robot = Oscar6() if robot is None else robot
        self.scenes = tuple(paper_scenes() if scenes is None else scenes)
        if not self.scenes:
            raise InvalidArgument("scenes must not be empty")
        self.chunk_size = chunk_size
        self.fused = bool(fused)
        self.world = World(self.robot, self.scenes, kernel=kernel)
        self.kinematics = self.world.kinematics
        self.sensors = self.world.sensors

    def per_trial_cost(self, rules: ReachRules) -> bool:
        """Whether a batch's cost under ``rules`` grows with its trials (the fused compiled
        loop, trial by trial) rather than staying nearly flat (the numpy lock-step loop,
        whose cost is mostly per move of the whole batch): splitting a batch pays only then.
        The fused loop runs the paper's six hand sensors at any range, along world axes or
        the hand's frame, in either reading, noisy or not (:meth:`HandKernel.reads
        <oscar_kit.world.compiled.HandKernel.reads>`)."""
        if rules.sensors.read_range_m is not None and rules.sensors.noisy:
            return False  # capped from a longer range: the step loop (Lockstep)
        sensors = rules.sensors.without_noise()
        if not self.fused or sensors.hand_six_frame is None:
            return False
        kernel = self.world.kernel(rules.mode)
        return isinstance(kernel, HandKernel) and kernel.reads(sensors)

    def tools(self, mode: Mode) -> tuple[BatchContacts, MoveChecker]:
        """The (cached) contact queries and move checker of a mode."""
        mover = self.world.motion(mode)
        return mover.contacts, mover

    def run_rules(
        self, w_in: npt.ArrayLike, w_out: npt.ArrayLike, trials: TrialBatch, rules: ReachRules
    ) -> BatchResult:
        """Run network *i* on trial *i*, all in lock-step (see base)."""
        n = len(trials)
        wi, wo = check_networks(w_in, w_out, n, rules.sensors.n_inputs)
        scene = check_scene_index(trials.placement, len(self.scenes))
        q0 = self.kinematics.validate(trials.start_q)
        # Trials sorted by scene keep each scene's rows together (one box transform per scene
        # in the sensors); the order changes no result and is undone at the end.
        order = np.argsort(scene, kind="stable")
        parts = []
        for s in range(0, n, self.chunk_size):
            rows = order[s : s + self.chunk_size]
            chunk = Lockstep(
                self.world,
                rules,
                q0[rows],
                trials.target[rows],
                scene[rows],
                trial_ids=rows.tolist(),
                noise=None if trials.noise is None else trials.noise.take(rows),
            )
            parts.append(run_networks(chunk, wi[rows], wo[rows], fused=self.fused))
        if not parts:
            return empty_result(self.robot.nq)
        return BatchResult.concatenate(parts).take(np.argsort(order))


__all__ = ["DEFAULT_CHUNK", "BatchedBackend", "run_networks"]
