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
from oscar_kit.network import decode_neurons
from oscar_kit.recipes import get_recipe, recipe_config
from oscar_kit.sane import HierarchicalSANE, SANEParams
from oscar_kit.sweep import Sweep

small = ok.tutorial_budget() == "small"

# %% [markdown]
# ## Ask / tell
# `ask` gives one genome per blueprint (its hidden neurons' label and weight genes; the network
# module decodes them into weight matrices); `tell` takes their fitness (NaN = failed) and
# returns the next generation's state. States are replaced, never modified.

# %%
sane = HierarchicalSANE()
state = sane.init(np.random.default_rng(0))
genomes = sane.ask(state)
w_in, w_out = decode_neurons(genomes.labels, genomes.weights)
print(len(genomes), "networks; weights in", w_in.shape, "out", w_out.shape)
state = sane.tell(state, np.random.default_rng(1).random(len(genomes)), np.random.default_rng(2))
print("generation", state.generation)

# %% [markdown]
# ## A short evolution run on the reach task
# `EvolutionConfig()` holds what the paper fixes (with raw weight scales). Each generation,
# each network gets one random training trial (the paper's noisy fitness); the generation's
# best is tested on the 50 test targets. The run writes a history, the best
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

# %% [markdown]
# ## Recipes: the paper's settings and the toolkit's
# A recipe is a named set of settings in which every knob is labelled: *paper*, *within the
# paper* (a point the paper leaves open and that we decided by measurement) or *beyond the
# paper*. `paper` follows the paper; `default` is the best we found (`docs/recipes.md` has the
# ablation over 5 seeds per variant). `oscar-kit evolve --recipe paper|default` runs one.
# After its SANE generations, `default` *polishes* the best network: CMA-ES adapts its gene
# weights (the connections stay) on 200 common trials per generation, and keeps the best on
# fixed selection trials of training targets (`oscar_kit.evolution.polish`; +11 points within
# 10 cm over 5 seeds). Then a *reflex* stage teaches the primary to avoid: CMA-ES adapts only
# its sensor weights, so that wherever no sensor sees anything the network moves as before, on
# trials of which half have the box in the way, with the sensors turned to the hand's frame
# (`oscar_kit.evolution.reflex`; `docs/recipes.md` has its measured effect).

# %%
for knob in get_recipe("default").knobs:
    print(f"{knob.name:24s} {knob.value!s:12s} {knob.label}")
recipe_run = recipe_config(
    "default",
    seed=0,
    generations=2 if small else 30,
    params={"n_neurons": 200, "n_blueprints": 40},
    final_protocol=False,
)
print("trials per network:", recipe_run.trials_per_network, "shared:", recipe_run.common_trials)
print("polish generations after SANE:", recipe_run.polish_generations)
print("reflex generations after the polish:", recipe_run.reflex_generations)
print("the reflex reads the sensors of layout:", recipe_run.reflex_sensors)

# %% [markdown]
# ## Comparing variants over seeds
# One run says little: the same settings span tens of points across seeds. `Sweep` runs a grid
# of named variants × seeds (on local processes with `workers=N`, or Ray), resumes a killed
# sweep, takes more seeds or variants into the same folder (the finished runs are read back),
# and writes `runs.csv`, `history.csv`, `summary.csv` and `comparison.png`. Choose by
# the validation columns (`val_*`, training targets); the test columns only report. The same
# from the shell: `oscar-kit sweep --variant raw --variant scaled:output_scale=0.1 --seeds 0-4
# --out DIR`.

# %%
tiny = {"generations": 2, "params": {"n_neurons": 200, "n_blueprints": 40}}
sweep = Sweep(
    {"raw": {}, "graded": {"output_scale": 0.1}},
    seeds=[0, 1] if small else range(5),
    out_dir=tempfile.mkdtemp(prefix="oscar_sweep_"),
    base=tiny if small else {"generations": 200},
)
for row in sweep.run(progress=False):
    print(
        f"{row['variant']:8s} seed {row['seed']}: validation {row['val_pct_within_10cm']:5.1f}% "
        f"within 10 cm, test {row['pct_within_10cm']:5.1f}%"
    )
