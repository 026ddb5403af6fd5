"""Can a 9-16-7 network learn ``joint-path``'s moves by imitation? DAgger, hand mode.

``joint-path`` (``baselines/joint_path.py``) moves every controlled joint at up to the full 5°
toward the nearest inverse-kinematics solution of the target: the fewest moves the step limit
allows. It knows the joint angles and the target's position; a network reads only the paper's
nine inputs. This experiment trains the networks' own architecture (dense 9-16-7, no bias, the
decoding of ``oscar_kit.controller.decode_action``) to imitate it by DAgger (Ross, Gordon and
Bagnell 2011), *beyond the paper* (the paper evolves its networks and has no teacher):

1. the teacher runs ``TRIALS`` training trials and every observation it meets is labelled with
   its own move (each joint's step over the full 5°, in [-1, 1]);
2. the network is fitted to all labels so far by L-BFGS on the squared error of its smooth
   move ``tanh(direction) * magnitude`` per joint, its override unit held below -1 (a primary
   does not stop);
3. the network then runs ``TRIALS`` new training trials itself, every observation it meets is
   labelled with the teacher's move from there, and step 2 is repeated: ``ITERATIONS`` rounds.

The training trials are the protocol's rules on training targets 100-399 (seed 1000 + the
run's seed), so the validation protocol (targets 0-99) stays held out; the network after each
round is scored on it, and the last round's also on the test protocol. The sensors read the
hand frame (``paper_camera``, the `default` recipe's reflex layout); the teacher ignores them.

Usage: ``python docs/experiments/imitation.py [--seeds 0-4] [--layout paper_camera] [--json
FILE]`` (about 10 min a seed with two side by side; ``docs/recipes.md``).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np
from scipy.optimize import minimize

import oscar_kit as ok
from baselines.joint_path import JointPathController
from oscar_kit.controller import PRIMARY_STEP_DEG
from oscar_kit.evaluation import protocol_trials, validation_targets
from oscar_kit.ik import ElbowArmIK
from oscar_kit.network import N_HIDDEN, N_OUTPUTS, sigmoid
from oscar_kit.reach.rules import ReachRules
from oscar_kit.scene import paper_scene
from oscar_kit.targets import paper_targets
from oscar_kit.world.layout import SensorLayout, get_layout

STEP_RAD = math.radians(PRIMARY_STEP_DEG)
#: Rounds of DAgger (the first on the teacher's own trials) and training trials per round.
ITERATIONS = 6
TRIALS = 800
#: The inputs' scale in the fit (the offsets and distances [cm] times 0.1, joint angles [rad]
#: as they are), folded into the saved network's weights.
INPUT_SCALE = 0.1
#: L-BFGS iterations per fit.
FIT_ITERATIONS = 400


def teacher_move(ik: ElbowArmIK, q: np.ndarray, target: np.ndarray) -> np.ndarray | None:
    """``joint-path``'s move from the controlled joints ``q`` [rad], each joint's step over the
    full step, or ``None`` where the target has no solution."""
    goal = ik.nearest(target, q)
    return None if goal is None else np.clip((goal - q) / STEP_RAD, -1.0, 1.0)


class Labeller:
    """A controller that moves as ``student`` (the teacher if ``None``) and records every
    observation's inputs with the teacher's move from there."""

    def __init__(self, student: ok.ControllerNetwork | None, ik: ElbowArmIK, controlled: list[int]):
        self.student, self.ik, self.controlled = student, ik, controlled
        self.inputs: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []

    def act(self, obs: ok.Observation) -> ok.Action:
        move = teacher_move(self.ik, np.asarray(obs.q)[self.controlled], obs.target)
        if move is not None:
            self.inputs.append(np.array(obs.vector))
            self.labels.append(move)
        if self.student is not None:
            return self.student.act(obs)
        return ok.Action.halt(3) if move is None else ok.Action(move * STEP_RAD)


def input_scales(n_inputs: int) -> np.ndarray:
    scales = np.full(n_inputs, INPUT_SCALE)
    scales[9:] = 1.0
    return scales


def loss_and_gradient(theta: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
    """Mean squared error of the smooth moves (n, 3) against the labels, plus the override's
    hinge, and its gradient in the flat weights ``theta`` (``w_in`` then ``w_out``)."""
    n_in = x.shape[1]
    w_in = theta[: N_HIDDEN * n_in].reshape(N_HIDDEN, n_in)
    w_out = theta[N_HIDDEN * n_in :].reshape(N_OUTPUTS, N_HIDDEN)
    xs = x * input_scales(n_in)
    hidden = sigmoid(xs @ w_in.T)
    out = hidden @ w_out.T
    direction = np.tanh(out[:, 0:6:2])
    magnitude = sigmoid(out[:, 1:6:2])
    error = direction * magnitude - y
    hinge = np.maximum(out[:, 6] + 1.0, 0.0)
    n = len(x)
    loss = (np.sum(error * error) + np.sum(hinge * hinge)) / n
    g = np.empty_like(out)
    g[:, 0:6:2] = 2.0 * error * magnitude * (1.0 - direction * direction)
    g[:, 1:6:2] = 2.0 * error * direction * magnitude * (1.0 - magnitude)
    g[:, 6] = 2.0 * hinge
    g /= n
    g_hidden = (g @ w_out) * hidden * (1.0 - hidden)
    return float(loss), np.concatenate([(g_hidden.T @ xs).ravel(), (g.T @ hidden).ravel()])


def network(theta: np.ndarray, layout: SensorLayout, seed: int) -> ok.ControllerNetwork:
    n_in = layout.n_inputs
    w_in = theta[: N_HIDDEN * n_in].reshape(N_HIDDEN, n_in) * input_scales(n_in)
    w_out = theta[N_HIDDEN * n_in :].reshape(N_OUTPUTS, N_HIDDEN)
    metadata = {
        "name": "dagger-joint-path",
        "mode": "hand",
        "joint_limits": "saturate",
        "sensors": layout.to_dict(),
        "seed": seed,
    }
    return ok.ControllerNetwork.from_matrices(w_in, w_out, "primary", metadata)


def summary(report: ok.Report) -> dict[str, float]:
    return {
        "pct_within_10cm": report.pct_within_10cm,
        "pct_collision": report.pct_collision,
        "mean_final_distance_cm": report.mean_final_distance_cm,
    }


def run(seed: int, layout: SensorLayout) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    robot = ok.Oscar6()
    ik = ElbowArmIK(robot)
    controlled = list(robot.controlled)
    rules = ReachRules(mode="hand", step_limit_deg=PRIMARY_STEP_DEG, sensors=layout)
    trials, _ = protocol_trials(robot, 1000 + seed, paper_targets().train[100:])
    tasks = {k: ok.ReachTask(robot, paper_scene(k), rules=rules) for k in range(12)}
    n_in = layout.n_inputs
    theta = np.concatenate(
        [rng.normal(0.0, 1.0, N_HIDDEN * n_in), rng.normal(0.0, 0.3, N_OUTPUTS * N_HIDDEN)]
    )
    x, y = np.zeros((0, n_in)), np.zeros((0, 3))
    student: ok.ControllerNetwork | None = None
    rounds = []
    for it in range(ITERATIONS):
        started = time.perf_counter()
        labeller = Labeller(student, ik, controlled)
        for i in rng.choice(len(trials), size=TRIALS, replace=False):
            t = trials[int(i)]
            tasks[t.placement].rollout(labeller, t.start_q, t.target)
        x = np.vstack([x, np.array(labeller.inputs)])
        y = np.vstack([y, np.array(labeller.labels)])
        fitted = minimize(
            loss_and_gradient,
            theta,
            args=(x, y),
            jac=True,
            method="L-BFGS-B",
            options={"maxiter": FIT_ITERATIONS},
        )
        theta = fitted.x
        student = network(theta, layout, seed)
        validation = summary(ok.evaluate(student, targets=validation_targets(), rules=rules))
        rounds.append({"labels": len(x), "loss": float(fitted.fun), "validation": validation})
        print(
            f"seed {seed} round {it}: {len(x)} labels, loss {fitted.fun:.3f}, validation "
            f"{validation['pct_within_10cm']:.1f}% within 10 cm, "
            f"{validation['pct_collision']:.1f}% collisions "
            f"({time.perf_counter() - started:.0f} s)",
            flush=True,
        )
    test = summary(ok.evaluate(network(theta, layout, seed), rules=rules))
    return {"seed": seed, "rounds": rounds, "test": test}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-4", help="e.g. 0-4 or 0,2")
    parser.add_argument("--layout", default="paper_camera")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi) + 1)) if hi else [int(s) for s in args.seeds.split(",")]
    layout = get_layout(args.layout)
    rules = ReachRules(mode="hand", step_limit_deg=PRIMARY_STEP_DEG, sensors=layout)
    teacher = summary(ok.evaluate(JointPathController(), targets=validation_targets(), rules=rules))
    print(f"teacher (joint-path), validation: {teacher}", flush=True)
    runs = [run(s, layout) for s in seeds]
    last = np.array([[r["rounds"][-1]["validation"][k] for k in teacher] for r in runs])
    test = np.array([[r["test"][k] for k in teacher] for r in runs])
    for name, a in (("validation", last), ("test", test)):
        mean, std = a.mean(axis=0), a.std(axis=0, ddof=1) if len(a) > 1 else np.zeros(3)
        print(
            f"students, last round, {name}: within 10 cm {mean[0]:.1f} ± {std[0]:.1f}%, "
            f"collisions {mean[1]:.1f} ± {std[1]:.1f}%, mean distance {mean[2]:.1f} ± "
            f"{std[2]:.1f} cm"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {"layout": args.layout, "teacher_validation": teacher, "runs": runs}, f, indent=1
            )


if __name__ == "__main__":
    main()
