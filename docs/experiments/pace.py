"""The networks' pace: how large their steps are, on the trials that need most of the 40 moves.

A trial needs at least ``ceil(max_j |q*_j - q_j| / 5°)`` moves, with ``q*`` the IK solution
nearest the start (``ElbowArmIK.full_pace_moves``), and the joint with the largest change is its
*bottleneck*. For each network, on the validation protocol (hand mode, its own rules), the
trials are grouped by that count as in ``move_budget.py``, and for each group:

* the share of trials ending within 10 cm (the protocol's count);
* the bottleneck joint's progress toward ``q*`` per move over the first 10 moves [deg] (5 at
  the full pace), the share of its moves that take 4.9° or more, and the share of its first
  20 moves that turn it away from ``q*``;
* the largest step each magnitude unit can take at all (every hidden unit with a positive
  weight on it at 1, the others at 0), under the network's ``full_step_at``.

Then the same network, its steps multiplied by ``k`` and clipped at 5° (a diagnostic wrapper,
not a controller of the toolkit): ``k`` = 1.25 on every move, and ``k`` = 1.5 only while a
component of the target offset is at the 10 cm cap (the target is far).

Usage: ``python docs/experiments/pace.py [NET.npz ...] [--json FILE]`` (the shipped hand
primary if no file is given; about 2 min a network on one core; ``docs/recipes.md``).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

import oscar_kit as ok
from oscar_kit.controller import PRIMARY_STEP_DEG, TARGET_CAP_CM, Action, Observation
from oscar_kit.evaluation import protocol_trials, validation_targets
from oscar_kit.ik import ElbowArmIK
from oscar_kit.network import sigmoid
from oscar_kit.pretrained import load_pretrained
from oscar_kit.scene import paper_scenes

#: Groups of trials by the moves they need: [lo, hi).
GROUPS = ((0, 20), (20, 25), (25, 41))
FULL = math.radians(PRIMARY_STEP_DEG)


class Boosted:
    """``net``'s steps times ``k``, clipped at the step limit; only while the target offset
    is at the cap in some component if ``far_only``."""

    def __init__(self, net: ok.ControllerNetwork, k: float, far_only: bool) -> None:
        self.net, self.k, self.far_only = net, k, far_only

    def act(self, observation: Observation) -> Action:
        action = self.net.act(observation)
        far = np.max(np.abs(observation.vector[:3])) >= TARGET_CAP_CM - 1e-9
        if action.stop or (self.far_only and not far):
            return action
        return Action(np.clip(action.dq * self.k, -FULL, FULL))


def largest_steps_deg(net: ok.ControllerNetwork) -> list[float]:
    """The largest step [deg] each magnitude unit can give: its positive weights summed,
    decoded under the network's rules (``full_step_at``)."""
    full = net.rules.full_step_at
    peaks = [float(sigmoid(np.array(row[row > 0].sum()))) for row in net.w_out[1:6:2]]
    return [PRIMARY_STEP_DEG * min(1.0, peak / full) for peak in peaks]


def measure(net: ok.ControllerNetwork) -> dict[str, object]:
    robot = ok.Oscar6()
    trials, _ = protocol_trials(robot, 0, validation_targets())
    ik = ElbowArmIK(robot)
    idx = list(robot.controlled)
    tasks = [ok.ReachTask(robot, s, rules=net.rules) for s in paper_scenes()]
    goal = [ik.nearest(t.target, t.start_q[idx]) for t in trials]
    need = np.array([ik.full_pace_moves(t.target, t.start_q[idx], FULL) for t in trials])

    within = np.zeros(len(trials), dtype=bool)
    progress = np.full(len(trials), np.nan)
    at_full = np.full(len(trials), np.nan)
    backward = np.full(len(trials), np.nan)
    for i, t in enumerate(trials):
        ep = tasks[t.placement].rollout(net, t.start_q, t.target)
        within[i] = ep.final_distance_cm < 10.0
        q = np.asarray(ep.q)[:, idx]
        q_star = goal[i]
        if q_star is None or len(q) < 2:
            continue
        j = int(np.argmax(np.abs(q_star - q[0])))
        steps = np.degrees(np.diff(q[:, j])) * np.sign(q_star[j] - q[0, j])
        progress[i] = float(steps[:10].mean())
        at_full[i] = float(np.mean(np.abs(steps) >= 4.9))
        backward[i] = float(np.mean(steps[:20] < 0.0))

    groups = []
    for lo, hi in GROUPS:
        sel = (need >= lo) & (need < hi)
        groups.append(
            {
                "moves": [lo, hi],
                "pct_trials": 100.0 * float(sel.mean()),
                "pct_within_10cm": 100.0 * float(within[sel].mean()),
                "bottleneck_progress_deg_per_move_first10": float(np.nanmean(progress[sel])),
                "pct_bottleneck_moves_at_4p9_deg": 100.0 * float(np.nanmean(at_full[sel])),
                "pct_bottleneck_moves_backward_first20": 100.0 * float(np.nanmean(backward[sel])),
            }
        )

    boosts = []
    for k, far_only in ((1.25, False), (1.5, True)):
        ctl = Boosted(net, k, far_only)
        w = np.zeros(len(trials), dtype=bool)
        hit = np.zeros(len(trials), dtype=bool)
        for i, t in enumerate(trials):
            ep = tasks[t.placement].rollout(ctl, t.start_q, t.target)
            w[i], hit[i] = ep.final_distance_cm < 10.0, ep.outcome == "collision"
        boosts.append(
            {
                "k": k,
                "far_only": far_only,
                "pct_within_10cm": 100.0 * float(w.mean()),
                "pct_collision": 100.0 * float(hit.mean()),
                "pct_within_10cm_by_group": [
                    100.0 * float(w[(need >= lo) & (need < hi)].mean()) for lo, hi in GROUPS
                ],
            }
        )
    return {
        "pct_within_10cm": 100.0 * float(within.mean()),
        "largest_steps_deg": largest_steps_deg(net),
        "groups": groups,
        "boosts": boosts,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("networks", nargs="*", help="network files (the shipped hand primary)")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args()
    nets = {p: ok.ControllerNetwork.load(p) for p in args.networks} or {
        "shipped hand primary": load_pretrained("primary", "hand")
    }
    out = {}
    for name, net in nets.items():
        out[name] = result = measure(net)
        print(name, json.dumps(result, indent=1), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
