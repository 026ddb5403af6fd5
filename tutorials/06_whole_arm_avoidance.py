# %% [markdown]
# # 06 · Whole-arm avoidance: sensors along the arm, generated scenes, a planner
#
# The paper's arm senses obstacles with six sensors on the hand and checks only the hand for
# collisions; its §6 names the next step: sensors along the arm, so that the whole arm avoids
# obstacles, and less regular obstacles. This tutorial shows the three pieces the toolkit has
# for it: sensor layouts as data, seeded scenes of random obstacles, and the two references a
# learned controller sits between (DLS, which sees nothing, and a motion planner, which sees
# everything), side by side with an evolved network that reads the arm layout.

# %%
import tempfile
from pathlib import Path

import numpy as np

import oscar_kit as ok
from baselines import DLSController
from baselines.planner import PlannerController
from oscar_kit.evolution import EvolutionConfig, EvolutionRun
from oscar_kit.reach.rules import ReachRules
from oscar_kit.sane import SANEParams
from oscar_kit.scene_gen import load_benchmark
from oscar_kit.viz import MeshcatViewer
from oscar_kit.world.layout import LAYOUTS

robot = ok.Oscar6()
small = ok.tutorial_budget() == "small"

# %% [markdown]
# ## Sensor layouts
# A layout lists sites: a point on a collision body (the hand sphere, a link's capsule) with ray
# directions in world axes or in the link's frame. `paper` is the paper's six hand sensors;
# `arm` adds two rings of four across the forearm (chosen by measurement:
# `docs/sensor_layouts.md`). A network's inputs are the 3 target offsets and its layout's
# sensors, and it records its layout.

# %%
for name, layout in LAYOUTS.items():
    sites = ", ".join(
        f"{s.name} on {s.body} ({len(s.directions)}, {s.frame})" for s in layout.sites
    )
    print(f"{name:6s} {layout.n_inputs:2d} inputs: {sites}")
noisy = LAYOUTS["arm"].replace(noise_cm=1.0, dropout=0.05, seed=7)
print("with noise:", noisy.noise_cm, "cm,", noisy.dropout, "dropout (seeded per trial)")

# %% [markdown]
# ## A generated scene
# `mixed-v1` is a named benchmark of seeded scenes of 2-4 boxes, cylinders, spheres and hulls
# (16 train, 8 held-out test), shipped as data.

# %%
bench = load_benchmark("mixed-v1")
scene = bench.test[0]
print(scene, [o.kind for o in scene.obstacles])

# %% [markdown]
# ## An arm-sensor network
# A short run here (the small budget evolves for seconds); `oscar-kit evolve --mode full_arm
# --sensors arm` runs the real thing.

# %%
config = EvolutionConfig(
    generations=3 if small else 60,
    seed=1,
    mode="full_arm",
    sensors="arm",
    params=SANEParams(n_neurons=80, n_blueprints=20) if small else SANEParams(),
    output_scale=0.1,
    final_protocol=False,
)
out = Path(tempfile.mkdtemp(prefix="oscar_arm_"))
net = EvolutionRun(config, out / "run", progress=False).run().best
print(net.name, "reads", net.rules.sensors.name, "with", net.n_inputs, "inputs")

# %% [markdown]
# ## Three controllers on the same trials of the generated scene
# Every controller runs under the same rules; the network under the layout it records.

# %%
rules = ReachRules(mode="full_arm", sensors="arm")
task = ok.ReachTask(robot, scene, rules=rules)
targets = [t for t in ok.paper_targets().test if task.valid_target(t)][: 3 if small else 20]
starts = [task.sample_start(np.random.default_rng([6, i])) for i in range(len(targets))]
controllers = {"DLS": DLSController(robot), "planner": PlannerController(robot), "SANE": net}
episodes = {}
for name, controller in controllers.items():
    episodes[name] = [task.rollout(controller, q, t) for q, t in zip(starts, targets, strict=True)]
    hits = sum(e.outcome == "collision" for e in episodes[name])
    near = np.mean([e.final_distance_cm < 10.0 for e in episodes[name]])
    print(f"{name:8s} within 10 cm {near:5.0%}   collisions {hits}/{len(targets)}")

# %% [markdown]
# ## Watch them side by side
# One trial, the three arms in one scene; the page is self-contained.

# %%
page = out / "three_controllers.html"
with MeshcatViewer(robot, scene, quiet=True) as viewer:
    viewer.play(
        [episodes[name][0] for name in controllers],
        labels=list(controllers),
        move_duration_s=0.1,
        title="full-arm mode, a mixed-v1 test scene: DLS, planner, SANE (arm sensors)",
    )
    viewer.save_html(page)
print(f"saved {page} ({page.stat().st_size / 1e6:.1f} MB)")
