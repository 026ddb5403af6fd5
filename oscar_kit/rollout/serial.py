"""The reference back-end: one :meth:`oscar_kit.ReachTask.rollout` per trial.

Why: this is the definition every faster back-end is checked against. Each trial runs the
serial task loop of design §5 with a :class:`oscar_kit.ControllerNetwork` built from the trial's
weight matrices (:meth:`ControllerNetwork.from_matrices`), so the serial back-end *is* the
toolkit's ordinary evaluation path, one trial at a time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from oscar_kit.controller import Action, Observation, decode_action
from oscar_kit.network import forward
from oscar_kit.reach.results import BatchResult
from oscar_kit.reach.rules import OUTCOMES, ReachRules
from oscar_kit.robot import Oscar6
from oscar_kit.rollout.base import RolloutBackend, TrialBatch, check_networks
from oscar_kit.scene import Scene, paper_scenes
from oscar_kit.task import ReachTask
from oscar_kit.world.contacts import check_scene_index
from oscar_kit.world.model import KernelChoice

FloatArray = npt.NDArray[np.float64]


class MatrixController:
    """A 9-16-7 network given by its weight matrices, at any step limit.

    It acts exactly as :meth:`ControllerNetwork.act` with ``step_limit_deg`` in place of the
    stage's limit.
    """

    def __init__(
        self, w_in: FloatArray, w_out: FloatArray, step_limit_deg: float, full_step_at: float = 1.0
    ) -> None:
        self.w_in, self.w_out = w_in, w_out
        self.step_limit_deg = step_limit_deg
        self.step_limit_rad = math.radians(step_limit_deg)
        self.full_step_at = full_step_at

    def act(self, observation: Observation) -> Action:
        """The network's move for an observation (reads only ``observation.vector``)."""
        return decode_action(
            forward(self.w_in, self.w_out, observation.vector),
            self.step_limit_rad,
            self.full_step_at,
        )


class SerialBackend(RolloutBackend):
    """Trials one after the other through :meth:`ReachTask.rollout`.

    Args:
        robot: The arm (the default OSCAR-6 if omitted).
        scenes: Scenes indexed by ``TrialBatch.placement`` (the 12 paper scenes if omitted).
        kernel: The move implementation of the tasks (``"auto"``, ``"numpy"``, ``"compiled"``;
            :class:`~oscar_kit.world.model.World`).
    """

    name = "serial"

    def __init__(
        self,
        robot: Oscar6 | None = None,
        scenes: Sequence[Scene] | None = None,
        *,
        kernel: KernelChoice = "auto",
    ) -> None:
        self.kernel: KernelChoice = kernel
        self.robot = Oscar6() if robot is None else robot
        self.scenes = tuple(paper_scenes() if scenes is None else scenes)
        self._tasks: dict[tuple[int, ReachRules], ReachTask] = {}

    def task(self, placement: int, rules: ReachRules) -> ReachTask:
        """The (cached) task of one scene under ``rules``."""
        key = (placement, rules)
        if key not in self._tasks:
            self._tasks[key] = ReachTask(
                self.robot, self.scenes[placement], rules=rules, kernel=self.kernel
            )
        return self._tasks[key]

    def run_rules(
        self, w_in: npt.ArrayLike, w_out: npt.ArrayLike, trials: TrialBatch, rules: ReachRules
    ) -> BatchResult:
        """Run network *i* on trial *i*, one :meth:`ReachTask.rollout` each (see base)."""
        n = len(trials)
        wi, wo = check_networks(w_in, w_out, n, rules.sensors.n_inputs)
        placement = check_scene_index(trials.placement, len(self.scenes))
        outcome = np.zeros(n, dtype=np.int64)
        score = np.zeros(n)
        final_cm = np.zeros(n)
        start_cm = np.zeros(n)
        moves = np.zeros(n, dtype=np.int64)
        final_q = np.zeros((n, self.robot.nq))
        for i in range(n):
            task = self.task(int(placement[i]), rules)
            # The rules' step limit, whatever stage it is: no stage is guessed from a number.
            controller = MatrixController(wi[i], wo[i], rules.step_limit_deg, rules.full_step_at)
            noise = None if trials.noise is None else trials.noise.take([i])
            ep = task.rollout(controller, trials.start_q[i], trials.target[i], noise=noise)
            outcome[i] = OUTCOMES.index(ep.outcome)
            score[i] = ep.score
            final_cm[i] = ep.final_distance_cm
            start_cm[i] = ep.start_distance_cm
            moves[i] = ep.moves
            final_q[i] = ep.q[-1]
        return BatchResult(outcome, score, final_cm, start_cm, moves, final_q)


__all__ = ["MatrixController", "SerialBackend"]
