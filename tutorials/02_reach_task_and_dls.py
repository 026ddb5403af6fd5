# %% [markdown]
# # 02 · The reach task and the direct-path (DLS) baseline
#
# A trial starts the arm in a random legal configuration; a controller moves joints 1-3 at
# most 5° per move until it stops, a move would be illegal or collide, or 40 moves are made.
# The score is the fraction of the start distance covered.

# %%
import numpy as np

import oscar_kit as ok
from baselines import DLSController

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
