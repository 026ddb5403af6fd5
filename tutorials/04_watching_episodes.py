# %% [markdown]
# # 04 · Watching episodes in meshcat
#
# `MeshcatViewer` starts its own meshcat server on 127.0.0.1 (and stops it by its process id
# when closed), draws the arm from the URDF's visual geometry, the floor, the obstacle and the
# target, and plays whole episodes as meshcat animations. Several episodes share one scene;
# the colliding link turns red at the refused move. `save_html` writes a self-contained page.

# %%
import tempfile
from pathlib import Path

import oscar_kit as ok
from baselines import DLSController
from oscar_kit.viz import MeshcatViewer, protocol_episode

robot = ok.Oscar6()

# %% [markdown]
# ## The same trial, two controllers
# `protocol_episode` re-runs one trial of the test protocol (same start as `evaluate`).

# %%
trial = dict(placement=4, target_index=0, robot=robot, mode="full_arm")
direct = protocol_episode(DLSController(robot), **trial)
wide = protocol_episode(DLSController(robot, damping_m=0.2), **trial)
for name, ep in {"DLS λ=0.05 m": direct, "DLS λ=0.2 m": wide}.items():
    contact = ", ".join(f"{c.body}-{c.other}" for c in ep.contacts)
    summary = f"{ep.outcome:9s} after {ep.moves:2d} moves, {ep.final_distance_cm:5.1f} cm"
    print(f"{name:14s} {summary} {contact}")

# %% [markdown]
# ## Play them and save a page
# In Jupyter, `viewer.jupyter_cell()` shows the live scene inline; `viewer.url` is the page of
# the live server.

# %%
out = Path(tempfile.mkdtemp(prefix="oscar_view_")) / "compare.html"
with MeshcatViewer(robot, show_sensors=True, quiet=True) as viewer:
    print("live at", viewer.url)
    viewer.play(
        [direct, wide],
        labels=["DLS baseline, λ = 0.05 m", "DLS, λ = 0.2 m"],
        move_duration_s=0.1,
        title="OSCAR-6, full-arm mode, placement 4, test target 0",
    )
    viewer.save_html(out)
print(f"saved {out} ({out.stat().st_size / 1e6:.1f} MB): open it in any browser, no server needed")

# %% [markdown]
# From the shell: `oscar-kit view --baseline dls --placement 2 --target 47 --html trial.html`,
# or without `--html` to watch live.
