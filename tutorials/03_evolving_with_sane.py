# %% [markdown]
# # 03 · Evolving a controller with Hierarchical SANE
#
# SANE evolves a population of *neurons* (each a list of (label, weight) genes wiring one
# hidden unit to inputs and outputs) and a population of *blueprints* (each 16 pointers to
# neurons: one network). This tutorial runs a short primary-stage evolution; the paper runs
# 200 generations with 1600 neurons and 200 blueprints (`oscar-kit evolve`).

# %%
import tempfile

import numpy as np

import oscar_kit as ok
from oscar_kit.evolution import EvolutionConfig, EvolutionRun
from oscar_kit.sane import HierarchicalSANE, SANEParams

small = ok.tutorial_budget() == "small"

# %% [markdown]
# ## Ask / tell
# `ask` builds one network per blueprint; `tell` takes their fitness (NaN = failed) and returns
# the next generation's state. States are replaced, never modified.

# %%
sane = HierarchicalSANE()
state = sane.init(np.random.default_rng(0))
networks = sane.ask(state)
print(len(networks), "networks; weights in", networks.w_in.shape, "out", networks.w_out.shape)
state = sane.tell(state, np.random.default_rng(1).random(len(networks)), np.random.default_rng(2))
print("generation", state.generation)

# %% [markdown]
# ## A short evolution run on the reach task
# Every generation, each network gets one random training trial (the paper's noisy fitness);
# the generation's best is tested on the 50 test targets. The run writes a history, the best
# network and checkpoints (a killed run resumes with `resume=True`).

# %%
params = SANEParams(n_neurons=200, n_blueprints=40) if small else SANEParams()
config = EvolutionConfig(
    generations=3 if small else 30, seed=0, params=params, final_protocol=False
)
out = tempfile.mkdtemp(prefix="oscar_sane_")
result = EvolutionRun(config, out, progress=False).run()
for row in result.history:
    print(
        f"gen {row['generation']:3d}  best train score {row['best_train_score']:+.3f}  "
        f"best-so-far test distance {row['best_so_far_mean_distance_cm']:6.1f} cm"
    )
best = ok.ControllerNetwork.load(f"{out}/best.npz")
print("best network from generation", best.metadata["generation"], "saved in", out)
