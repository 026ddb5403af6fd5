"""How much of the reaching gap is the 40-move budget (hand mode, validation protocol).

Two measurements:

1. **Trials by the moves they need.** A trial needs at least ``ceil(max_j |q*_j - q_j| / 5°)``
   moves, with ``q*`` the IK solution nearest the start in that measure (``ElbowArmIK``): every
   joint at the full 5° toward it, as ``joint-path`` moves (the floor and the boxes ignored).
   The trials are grouped by that count, and for each group the table gives the share of trials
   ending within 10 cm for the networks, DLS and ``joint-path``, on the paper placements and
   with the boxes removed (the same starts and targets).
2. **More moves, the same networks.** Each network, and DLS, on the protocol with 40 (the
   paper's), 60 and 80 moves, nothing else changed: within 10 cm, collisions, and trials
   ending 20 cm or more away.

A trial counts as within 10 cm (or 20 cm or more away) only if it ends there without a
collision or an illegal move; the protocol's own count takes every trial ending within 10 cm.

Usage: ``python docs/experiments/move_budget.py NET.npz [NET.npz ...] [--json FILE]``
(about 2 min plus 20 s per network; ``docs/recipes.md``).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import sys

import numpy as np

import oscar_kit as ok
from baselines import make_baseline
from oscar_kit.controller import PRIMARY_STEP_DEG
from oscar_kit.evaluation import Trial, protocol_trials, validation_targets
from oscar_kit.ik import ElbowArmIK
from oscar_kit.reach.rules import OUTCOMES
from oscar_kit.rollout import BatchedBackend, TrialBatch
from oscar_kit.scene import paper_scenes

#: Groups of trials by the moves ``joint-path`` needs with the boxes removed: [lo, hi).
EDGES = (0, 10, 20, 25, 30, 35, 41)
#: Move budgets of the second measurement (the paper's 40 first).
BUDGETS = (40, 60, 80)
COLLISION, ILLEGAL = OUTCOMES.index("collision"), OUTCOMES.index("illegal")


def _classes(distance_cm: np.ndarray, outcome: np.ndarray) -> dict[str, np.ndarray]:
    hit, illegal = outcome == COLLISION, outcome == ILLEGAL
    return {
        "within": (distance_cm < 10.0) & ~hit & ~illegal,
        "collision": hit,
        "far": (distance_cm >= 20.0) & ~hit & ~illegal,
    }


def _baseline_runs(
    robot: ok.Oscar6, trials: list[Trial], scenes: list[ok.Scene], name: str
) -> tuple[np.ndarray, np.ndarray]:
    """Final distance [cm] and outcome index of baseline ``name`` on each trial."""
    controller = make_baseline(name, robot)
    tasks = [ok.ReachTask(robot, scene) for scene in scenes]
    d, o = [], []
    for t in trials:
        ep = tasks[t.placement].rollout(controller, t.start_q, t.target)
        d.append(100.0 * float(np.linalg.norm(ep.hand[-1] - t.target)))
        o.append(OUTCOMES.index(ep.outcome))
    return np.array(d), np.array(o)


def main(paths: list[str], json_path: str | None) -> None:
    robot = ok.Oscar6()
    trials, _ = protocol_trials(robot, 0, validation_targets())
    batch = TrialBatch.from_trials(trials)
    boxes = list(paper_scenes())
    free = [ok.Scene(obstacles=[], floor=True)] * len(boxes)
    ik = ElbowArmIK(robot)
    idx, step = list(robot.controlled), np.radians(PRIMARY_STEP_DEG)
    needed = np.array([ik.full_pace_moves(t.target, t.start_q[idx], step) for t in trials])
    starts = np.array([t.start_q for t in trials])
    targets = np.array([t.target for t in trials])
    hands = np.array([robot.hand_position(q) for q in starts])
    turn = np.degrees(
        np.arctan2(targets[:, 1], targets[:, 0]) - np.arctan2(hands[:, 1], hands[:, 0])
    )
    turn = np.abs((turn + 180.0) % 360.0 - 180.0)
    start_cm = 100.0 * np.linalg.norm(targets - hands, axis=1)

    within: dict[str, dict[str, list[np.ndarray]]] = {"boxes": {}, "free": {}}
    hits: list[np.ndarray] = []
    for where, scenes in (("boxes", boxes), ("free", free)):
        for name in ("dls", "joint-path"):
            d, o = _baseline_runs(robot, trials, scenes, name)
            within[where][name] = [_classes(d, o)["within"]]
        backend = BatchedBackend(robot, scenes=scenes)
        nets = within[where].setdefault("networks", [])
        for path in paths:
            net = ok.ControllerNetwork.load(path)
            r = backend.run_rules(net.w_in, net.w_out, batch, net.rules)
            c = _classes(np.asarray(r.final_distance_cm), np.asarray(r.outcome))
            nets.append(c["within"])
            if where == "boxes":
                hits.append(c["collision"])

    groups = []
    print(f"{len(trials)} validation trials, {len(paths)} network(s); within 10 cm [%]")
    print(
        "moves needed | trials | base turn | start | within 10 cm: networks / DLS / joint-path"
        " | the networks' collisions"
    )
    for lo, hi in itertools.pairwise(EDGES):
        sel = (needed >= lo) & (needed < hi)
        if not sel.any():
            continue
        row: dict[str, object] = {
            "moves": [lo, hi],
            "pct_trials": 100.0 * float(sel.mean()),
            "median_turn_deg": float(np.median(turn[sel])),
            "median_start_cm": float(np.median(start_cm[sel])),
        }
        cells = []
        for where in ("boxes", "free"):
            for name in ("networks", "dls", "joint-path"):
                pct = [100.0 * float(w[sel].mean()) for w in within[where][name]]
                row[f"{where}_{name}"] = pct
                cells.append(f"{np.mean(pct):5.1f}")
        collided = [100.0 * float(h[sel].mean()) for h in hits]
        row["boxes_networks_collisions"] = collided
        groups.append(row)
        print(
            f"[{lo:2d}, {hi:2d}) | {100 * sel.mean():4.1f}% | {row['median_turn_deg']:4.0f} deg | "
            f"{row['median_start_cm']:4.0f} cm | boxes: {' / '.join(cells[:3])} | "
            f"no boxes: {' / '.join(cells[3:])} | {np.mean(collided):4.1f}"
        )

    budgets = []
    print("moves | controller | within 10 cm | collisions | >= 20 cm away [%]")
    backend = BatchedBackend(robot)
    dls = make_baseline("dls", robot)
    for moves in BUDGETS:
        for path in paths:
            net = ok.ControllerNetwork.load(path)
            rules = dataclasses.replace(net.rules, max_moves=moves)
            r = backend.run_rules(net.w_in, net.w_out, batch, rules)
            c = _classes(np.asarray(r.final_distance_cm), np.asarray(r.outcome))
            budgets.append({"moves": moves, "controller": path} | _pcts(c))
            print(f"{moves} | {path} | " + " | ".join(f"{v:.1f}" for v in _pcts(c).values()))
        report = ok.evaluate(
            dls, mode="hand", targets=validation_targets(), max_moves=moves, keep_episodes=True
        )
        d = np.array([e.final_distance_cm for e in report.episodes])
        o = np.array([OUTCOMES.index(e.outcome) for e in report.episodes])
        budgets.append({"moves": moves, "controller": "dls"} | _pcts(_classes(d, o)))
        print(f"{moves} | dls | " + " | ".join(f"{v:.1f}" for v in _pcts(_classes(d, o)).values()))
    if json_path:
        with open(json_path, "w") as f:
            json.dump({"networks": paths, "groups": groups, "budgets": budgets}, f, indent=1)


def _pcts(classes: dict[str, np.ndarray]) -> dict[str, float]:
    return {f"pct_{k}": 100.0 * float(v.mean()) for k, v in classes.items()}


if __name__ == "__main__":
    args = sys.argv[1:]
    out = None
    if "--json" in args:
        i = args.index("--json")
        out = args[i + 1]
        del args[i : i + 2]
    main(args, out)
