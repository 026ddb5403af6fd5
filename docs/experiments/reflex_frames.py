"""Can a memoryless controller of the network's own inputs avoid the box? In which sensor frame?

The controller is ``camera-linear`` (one fixed matrix ``G`` on the capped camera-frame offset,
``baselines/camera_linear.py``) plus a reflex on the six hand sensors, and nothing else: no
joint angles, no Jacobian of the current pose. A sensor ``i`` that reads ``s_i < T`` cm is
*close* by ``c_i = (T - s_i) / T``. The reflex works on the nominal hand motion
``v = G^-1 dq`` (the camera frame, at the matrix's nominal pose): with ``slide`` it removes
the part of ``v`` towards each close sensor, and it pushes away by ``k c_i 5 cm`` along that
sensor's direction; ``dq = G v`` is then scaled to 5°.

The reflex takes the sensors' directions to be the camera frame's axes. Under the layout
``paper_camera`` (the sensors turn with the hand) that is what they are. Under the design's
``paper`` layout (world axes) they are not, and without the joint angles the controller cannot
know how the world axes lie in the camera frame. So the same reflex on the same inputs tests
whether the sensors' frame lets a function of the 9 inputs avoid (``docs/recipes.md``).

Usage: ``python docs/experiments/reflex_frames.py [T k slide layout]``. With no arguments it
prints the table of ``docs/recipes.md`` (validation protocol, 1,153 trials each; 2 min).
"""

from __future__ import annotations

import math
import sys

import numpy as np

import oscar_kit as ok
from baselines import CameraLinearController
from oscar_kit.evaluation import protocol_trials, validation_targets
from oscar_kit.reach.rules import ReachRules
from oscar_kit.scene import paper_scene
from oscar_kit.world.layout import WORLD_SIX, get_layout

#: The six sensors' directions, as the reflex takes them: the camera frame's axes.
DIRECTIONS = np.array(WORLD_SIX)
#: The largest step of a joint per move [rad].
STEP_RAD = math.radians(5.0)


class ReflexController:
    """``camera-linear`` plus a sensor reflex in the camera frame (module docstring)."""

    def __init__(self, robot: ok.Oscar6, threshold_cm: float, push: float, slide: bool) -> None:
        self.base = CameraLinearController(robot)
        self.to_joints = self.base.matrix
        self.to_hand = np.linalg.inv(self.to_joints)
        self.threshold_cm, self.push, self.slide = threshold_cm, push, slide

    def act(self, obs: ok.Observation) -> ok.Action:
        action = self.base.act(obs)
        if action.stop or self.threshold_cm <= 0.0:
            return action
        close = np.clip((self.threshold_cm - obs.sensors_cm) / self.threshold_cm, 0.0, 1.0)
        if not close.any():
            return action
        v = self.to_hand @ action.dq
        for i in np.flatnonzero(close):
            toward = float(v @ DIRECTIONS[i])
            if self.slide and toward > 0.0:
                v = v - close[i] * toward * DIRECTIONS[i]
            v = v - self.push * close[i] * 0.05 * DIRECTIONS[i]
        dq = self.to_joints @ v
        largest = float(np.abs(dq).max())
        return ok.Action(dq * min(1.0, STEP_RAD / largest) if largest > 0.0 else dq)


def run(threshold_cm: float, push: float, slide: bool, layout: str) -> tuple[float, float]:
    """Within 10 cm without a collision, and collisions [%], on the validation protocol."""
    robot = ok.Oscar6()
    trials, _ = protocol_trials(robot, 0, validation_targets())
    rules = ReachRules(mode="hand", joint_limits="saturate", sensors=get_layout(layout))
    tasks: dict[int, ok.ReachTask] = {}
    hits = within = 0
    for t in trials:
        if t.placement not in tasks:
            tasks[t.placement] = ok.ReachTask(robot, paper_scene(t.placement), rules=rules)
        controller = ReflexController(robot, threshold_cm, push, slide)
        ep = tasks[t.placement].rollout(controller, t.start_q, t.target)
        hit = ep.outcome == "collision"
        hits += hit
        within += ep.final_distance_cm < 10.0 and not hit
    return 100.0 * within / len(trials), 100.0 * hits / len(trials)


def main(argv: list[str]) -> None:
    if argv:
        rows = [(float(argv[0]), float(argv[1]), argv[2] == "1", argv[3])]
    else:
        rows = [
            (0.0, 0.0, False, "paper_camera"),
            (10.0, 3.0, False, "paper"),
            (10.0, 3.0, True, "paper_camera"),
            (10.0, 3.0, False, "paper_camera"),
            (10.0, 1.0, True, "paper_camera"),
            (6.0, 1.0, True, "paper_camera"),
        ]
    print("T [cm], push k, slide, layout: within 10 cm [%], collisions [%]")
    for threshold, push, slide, layout in rows:
        within, hits = run(threshold, push, slide, layout)
        print(f"{threshold:4.0f} {push:3.0f} {slide!s:5} {layout:13s}: {within:5.1f} {hits:5.1f}")


if __name__ == "__main__":
    main(sys.argv[1:])
