# %% [markdown]
# # 05 · Your own obstacles and controllers
#
# Scenes take any watertight trimesh solid; controllers are any object with `act`. This is
# how you would test a new idea against the paper's setting.

# %%
import numpy as np
import trimesh

import oscar_kit as ok
from baselines import DLSController

robot = ok.Oscar6()

# %% [markdown]
# ## A scene of your own: a table and a cylindrical post

# %%
table = ok.box([0.7, 0.0, 0.30], [0.5, 0.8, 0.04], name="table")
post = trimesh.creation.cylinder(radius=0.06, height=0.5, sections=48)
post.apply_translation([0.55, 0.25, 0.57])
scene = ok.Scene([table, post], floor=True, name="workbench")
print(scene, [o.kind for o in scene.obstacles])
checker = ok.CollisionChecker(robot, scene, mode="full_arm")

# %% [markdown]
# ## A controller of your own: DLS that backs off when a sensor fires


# %%
class CautiousDLS:
    """The DLS step, plus a push away from any obstacle closer than 3 cm to the hand."""

    def __init__(self, robot: ok.Oscar6) -> None:
        self.dls = DLSController(robot)
        self.robot = robot

    def reset(self) -> None:
        self.dls.reset()

    def act(self, obs: ok.Observation) -> ok.Action:
        action = self.dls.act(obs)
        close = obs.sensors_cm < 3.0
        if action.stop or not close.any():
            return action
        away = -(ok.SENSOR_DIRECTIONS[close]).sum(axis=0) * 0.05  # [m], opposite the obstacle
        jac = self.robot.hand_jacobian(obs.q)[:, :3]
        dq = action.dq + np.linalg.lstsq(jac, away, rcond=None)[0]
        limit = np.radians(5.0)
        return ok.Action(dq * min(1.0, limit / np.abs(dq).max()))


task = ok.ReachTask(robot, scene, mode="full_arm")
rng = np.random.default_rng(3)
n = 5 if ok.tutorial_budget() == "small" else 40
targets = [t for t in ok.paper_targets().test if task.valid_target(t)][:n]
for name, controller in {"dls": DLSController(robot), "cautious": CautiousDLS(robot)}.items():
    episodes = [
        task.rollout(controller, task.sample_start(np.random.default_rng([3, i])), t)
        for i, t in enumerate(targets)
    ]
    collisions = sum(e.outcome == "collision" for e in episodes)
    mean = np.mean([e.final_distance_cm for e in episodes])
    print(f"{name:9s} collisions {collisions}/{len(episodes)}  mean final distance {mean:.1f} cm")
