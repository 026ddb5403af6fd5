# %% [markdown]
# # 02 · The reach task and the direct-path (DLS) baseline
#
# A trial starts the arm in a random legal configuration; a controller moves joints 1-3 at
# most 5° per move until it stops, a move would be illegal or collide, or 40 moves are made.
# The score is the fraction of the start distance covered.

# %%
import numpy as np

import oscar_kit as ok
from baselines import CameraLinearController, DLSController, JointPathController

robot = ok.Oscar6()
targets = ok.paper_targets()
print("train", targets.train.shape, "test", targets.test.shape)

# %% [markdown]
# ## One trial

# %%
task = ok.ReachTask(robot, ok.paper_scene(2), mode="hand")
start = task.sample_start(np.random.default_rng(0))
episode = task.rollout(DLSController(robot), start, targets.test[1])
print(
    f"{episode.outcome} after {episode.moves} moves: {episode.start_distance_cm:.1f} cm -> "
    f"{episode.final_distance_cm:.2f} cm, score {episode.score:.3f}"
)

# %% [markdown]
# ## Your own controller
# Anything with `act(observation) -> Action` is a controller. `observation.vector` holds the
# paper's 9 network inputs (target offset in the camera frame, capped at ±10 cm, then the six
# sensors); `observation.q`, `.hand` and `.target` are there for model-based controllers.


# %%
class Greedy:
    """Moves joint 1 toward the target's azimuth and stops when aligned."""

    def act(self, obs: ok.Observation) -> ok.Action:
        error = np.arctan2(obs.target[1], obs.target[0]) - np.arctan2(obs.hand[1], obs.hand[0])
        if abs(error) < np.radians(1):
            return ok.Action.halt()
        return ok.Action(np.array([np.clip(error, -np.radians(5), np.radians(5)), 0.0, 0.0]))


print(task.rollout(Greedy(), start, targets.test[1]).outcome)

# %% [markdown]
# ## The test protocol
# Every test target × every placement where the target keeps 7 cm from the box, seeded
# starts. The DLS controller never reads the sensors: in hand mode it hits the box in about
# 11% of the trials, as the paper's fixed controller did (`docs/calibration.md`).

# %%
placements = [0, 2, 4] if ok.tutorial_budget() == "small" else None
report = ok.evaluate(DLSController(robot), mode="hand", seed=0, robot=robot, placements=placements)
for label, value in report.table():
    print(f"{label:24s} {value}")

# %% [markdown]
# ## Two yardsticks
# `JointPathController` knows the joint angles and solves the IK in closed form: it moves every
# joint at the full 5° toward the nearest solution, the fewest moves any controller can take,
# and is blind to the box. `CameraLinearController` reads only what a network reads of the
# target (the capped camera-frame offset) and maps it to joint steps with one fixed matrix.
# Together they bracket what the evolved networks should reach (`docs/evolution_findings.md`).

# %%
for controller in (JointPathController(robot), CameraLinearController(robot)):
    r = ok.evaluate(controller, mode="hand", seed=0, robot=robot, placements=placements)
    print(
        f"{r.controller:14s} within 10 cm {r.pct_within_10cm:5.1f}%  "
        f"collisions {r.pct_collision:4.1f}%  illegal {r.pct_illegal:4.1f}%"
    )
