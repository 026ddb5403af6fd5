"""The trials a network ends 20 cm or more from the target without a collision (validation
protocol, hand mode): how they end, how far they start, where they end (the base's turn left,
the radial and height offsets, the upper arm's angle), how fast the network moves there, and
what DLS and ``joint-path`` do on the same trials; and whether pace is what they lack: the
network with every move made at the full 5° (each joint's direction kept) wherever a capped
offset component reads ±10 cm, on these trials and on all.

Usage: ``python docs/experiments/far_starts.py NET.npz`` (about 2 min; ``docs/recipes.md``).
"""

from __future__ import annotations

import sys
from collections import Counter

import numpy as np

import oscar_kit as ok
from baselines import make_baseline
from oscar_kit.controller import PRIMARY_STEP_DEG, TARGET_CAP_CM
from oscar_kit.evaluation import protocol_trials, validation_targets
from oscar_kit.scene import paper_scene

#: Trials ending at least this far from the target [cm] count as far misses.
FAR_CM = 20.0
#: Progress over the last moves [cm] below which a trial counts as stuck.
STUCK_CM = 2.0
LAST_MOVES = 10


class FullPaceWhenFar:
    """``net`` with each move at the full step (its joints' directions kept) wherever one of
    the capped offset components reads the cap: a diagnostic, not a controller."""

    def __init__(self, net: ok.ControllerNetwork) -> None:
        self.net = net

    def act(self, obs: ok.Observation) -> ok.Action:
        action = self.net.act(obs)
        if action.stop or not np.any(np.abs(obs.offset_cm) >= TARGET_CAP_CM):
            return action
        return ok.Action(np.sign(action.dq) * np.radians(PRIMARY_STEP_DEG))


def _within(ep: ok.Episode, target: np.ndarray) -> bool:
    return ep.outcome not in ("collision", "illegal") and bool(
        np.linalg.norm(ep.hand[-1] - target) < 0.10
    )


def main(path: str) -> None:
    net = ok.ControllerNetwork.load(path)
    robot = ok.Oscar6()
    trials, _ = protocol_trials(robot, 0, validation_targets())
    tasks: dict[int, ok.ReachTask] = {}
    far, rows, where = [], [], []
    for t in trials:
        if t.placement not in tasks:
            tasks[t.placement] = ok.ReachTask(robot, paper_scene(t.placement), rules=net.rules)
        ep = tasks[t.placement].rollout(net, t.start_q, t.target)
        start_cm = 100.0 * float(np.linalg.norm(ep.hand[0] - t.target))
        end_cm = 100.0 * float(np.linalg.norm(ep.hand[-1] - t.target))
        if end_cm < FAR_CM or ep.outcome == "collision":
            continue
        pace = np.abs(np.diff(ep.q[:, :3], axis=0)) / np.radians(PRIMARY_STEP_DEG)
        before = 100.0 * float(
            np.linalg.norm(ep.hand[-min(LAST_MOVES + 1, len(ep.hand))] - t.target)
        )
        far.append(t)
        rows.append((ep.outcome, start_cm, end_cm, float(pace.mean()), before - end_cm))
        hand = ep.hand[-1]
        turn = np.degrees(np.arctan2(t.target[1], t.target[0]) - np.arctan2(hand[1], hand[0]))
        where.append(
            (
                abs((turn + 180.0) % 360.0 - 180.0),
                100.0 * float(np.hypot(*t.target[:2]) - np.hypot(*hand[:2])),
                100.0 * float(t.target[2] - hand[2]),
                float(np.degrees(ep.q[0, 1])),
                float(np.degrees(ep.q[-1, 1])),
            )
        )
    print(
        f"{path}: {len(far)} of {len(trials)} trials end >= {FAR_CM:g} cm away without a "
        f"collision; outcomes {dict(Counter(r[0] for r in rows))}"
    )
    a = np.array([r[1:] for r in rows])
    print(
        f"start: median {np.median(a[:, 0]):.0f} cm; end: median {np.median(a[:, 1]):.0f} cm; "
        f"pace: median {100 * np.median(a[:, 2]):.0f}% of the full step; stuck (< {STUCK_CM:g} "
        f"cm over the last {LAST_MOVES} moves): {100 * np.mean(a[:, 3] < STUCK_CM):.0f}%"
    )
    w = np.median(np.array(where), axis=0)
    print(
        f"where they end (medians): base turn left {w[0]:.0f} deg; target - hand: radially "
        f"{w[1]:.0f} cm, in height {w[2]:.0f} cm; upper arm (joint 2) {w[3]:.0f} deg at the "
        f"start, {w[4]:.0f} deg at the end"
    )
    for name in ("dls", "joint-path"):
        controller = make_baseline(name, robot)
        ends = [tasks[t.placement].rollout(controller, t.start_q, t.target) for t in far]
        within = np.mean(
            [np.linalg.norm(e.hand[-1] - t.target) < 0.10 for e, t in zip(ends, far, strict=True)]
        )
        print(f"{name} on these trials: within 10 cm {100 * within:.0f}%")
    fast = FullPaceWhenFar(net)
    on_far = np.mean(
        [_within(tasks[t.placement].rollout(fast, t.start_q, t.target), t.target) for t in far]
    )
    before = np.mean(
        [_within(tasks[t.placement].rollout(net, t.start_q, t.target), t.target) for t in trials]
    )
    after = np.mean(
        [_within(tasks[t.placement].rollout(fast, t.start_q, t.target), t.target) for t in trials]
    )
    print(
        f"full pace where an offset reads the cap: these trials within 10 cm {100 * on_far:.0f}%; "
        f"all trials {100 * before:.1f}% -> {100 * after:.1f}%"
    )


if __name__ == "__main__":
    main(sys.argv[1])
