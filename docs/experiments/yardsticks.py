"""Yardsticks for the evolved primary networks: what simple controllers reach on the protocol.

Runs the SPEC §5 test protocol (seed 0, hand mode, 587 trials) for each controller twice: with
the paper's boxes and with the boxes removed (same starts and targets), and prints one table.

    python docs/experiments/yardsticks.py            # about 2 minutes on one core

The controllers: the joint-path reference (knows the joint angles and the IK, fewest moves, blind
to obstacles), the DLS baseline, the camera-linear controller (reads only the network's three
offset inputs), the same with its steps saturated at the joint limits (so a limit no longer ends
the trial: a diagnostic of the illegal-move rule, not a legal controller of the task), and the
shipped evolved primary. See ``docs/evolution_findings.md``.
"""

from __future__ import annotations

import numpy as np

import oscar_kit as ok
from baselines import CameraLinearController, DLSController, JointPathController
from oscar_kit.evaluation import protocol_trials, summarize
from oscar_kit.task import ReachTask


class LimitSaturated:
    """Diagnostic wrapper: clip a controller's steps so no joint passes its limit."""

    def __init__(self, inner: ok.Controller, robot: ok.Oscar6) -> None:
        self.inner = inner
        self.name = f"{getattr(inner, 'name', 'controller')} + limit saturation"
        self.lower = robot.lower[list(robot.controlled)]
        self.upper = robot.upper[list(robot.controlled)]
        self.idx = list(robot.controlled)

    def act(self, observation: ok.Observation) -> ok.Action:
        action = self.inner.act(observation)
        if action.stop:
            return action
        q = np.asarray(observation.q)[self.idx]
        return ok.Action(np.clip(action.dq, self.lower - q, self.upper - q))


def protocol(controller: ok.Controller, robot: ok.Oscar6, boxes: bool) -> ok.Report:
    trials, skipped = protocol_trials(robot, seed=0)
    tasks: dict[int, ReachTask] = {}
    episodes = []
    for trial in trials:
        if trial.placement not in tasks:
            scene = ok.paper_scene(trial.placement) if boxes else ok.Scene([], floor=True)
            tasks[trial.placement] = ReachTask(robot, scene, mode="hand")
        episodes.append(tasks[trial.placement].rollout(controller, trial.start_q, trial.target))
    return summarize(
        episodes,
        controller=str(getattr(controller, "name", "controller")),
        mode="hand",
        seed=0,
        skipped=skipped,
        wall_time_s=0.0,
    )


def main() -> None:
    robot = ok.Oscar6()
    controllers: list[ok.Controller] = [
        JointPathController(robot),
        DLSController(robot),
        CameraLinearController(robot),
        LimitSaturated(CameraLinearController(robot), robot),
        ok.load_pretrained("primary", mode="hand"),
    ]
    print(
        "| controller | boxes | within 10 cm | mean final distance | collisions | illegal "
        "| 40 moves used |"
    )
    print("|---|---|---|---|---|---|---|")
    for controller in controllers:
        for boxes in (False, True):
            r = protocol(controller, robot, boxes)
            print(
                f"| {r.controller} | {'yes' if boxes else 'no'} | {r.pct_within_10cm:.1f}% "
                f"| {r.mean_final_distance_cm:.1f} cm | {r.pct_collision:.1f}% "
                f"| {r.pct_illegal:.1f}% | {r.pct_max_moves:.1f}% |",
                flush=True,
            )


if __name__ == "__main__":
    main()
