# %% [markdown]
# # 01 · The OSCAR-6 arm: kinematics, collisions and sensors
#
# oscar_kit loads the OSCAR-6 URDF (`urdf/oscar6.urdf`) into Pinocchio for kinematics and
# checks collisions with python-fcl. Everything inside is SI: metres and radians. The paper's
# centimetres appear only in the sensor readings and the controller inputs.

# %%
import numpy as np

import oscar_kit as ok

robot = ok.Oscar6()
print(robot.describe())

# %% [markdown]
# ## Forward kinematics and the hand Jacobian
# `q` has one entry per joint; only joints 1-3 are controlled in the reach task.

# %%
q = robot.full_q(np.radians([-15.0, 60.0, 40.0]))
print("hand [m]:", robot.hand_position(q).round(4))
jac = robot.hand_jacobian(q)  # (3, 6), world-aligned [m/rad]
print("J (joints 1-3):\n", jac[:, :3].round(3))

# A central finite difference agrees with the analytic Jacobian.
eps = 1e-6
fd = np.column_stack(
    [
        (robot.hand_position(q + eps * np.eye(6)[j]) - robot.hand_position(q - eps * np.eye(6)[j]))
        / (2 * eps)
        for j in range(6)
    ]
)
print("max |J - FD| =", float(np.abs(jac - fd).max()))

# %% [markdown]
# ## A scene, collisions and clearance
# The paper has 12 box placements; `paper_scene(k)` builds one with the floor.
# `"full_arm"` checks every link (the toolkit's default), `"hand"` only the hand sphere
# (the paper's rule).

# %%
scene = ok.paper_scene(2)
full = ok.CollisionChecker(robot, scene, mode="full_arm")
hand = ok.CollisionChecker(robot, scene, mode="hand")
for label, q_deg in {"clear": [-15, 70, 0], "through the box": [-15, 100, 0]}.items():
    q = robot.full_q(np.radians(q_deg))
    report = full.check(q)
    print(
        f"{label:16s} full_arm: {[f'{c.body}-{c.other}' for c in report.contacts]}  "
        f"hand: {hand.in_collision(q)}  clearance {full.min_distance(q):+.3f} m"
    )

# %% [markdown]
# ## The six proximity sensors
# Rays along world −x, +x, −y, +y, +z, −z from the hand sphere's surface, 10 cm range,
# read in cm; 10.0 means nothing is in range.

# %%
q = robot.full_q(np.radians([-15, -15, 135]))  # hand just above the box
print(dict(zip(ok.SENSOR_NAMES, full.proximity_cm(q).round(2).tolist(), strict=True)))
