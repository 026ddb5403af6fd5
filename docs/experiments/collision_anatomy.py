"""Where and how a controller collides, on the validation protocol (hand mode).

For each trial: whether the straight segment from the start hand position to the target passes
within the hand radius of the box (the box is *in the way*); for each collision: the distance
to the target and the smallest sensor reading before the move that hit, the move it happened
on, and whether the box lay between the hand and the target then; and the share of the
collisions that six hand-frame sensors of 10, 15, 20 and 30 cm range would have seen there
(a reading below the range before the move that hits).

Usage: ``python docs/experiments/collision_anatomy.py dls|NET.npz`` (about 1 min;
``docs/recipes.md``).
"""

from __future__ import annotations

import sys

import numpy as np
import numpy.typing as npt

import oscar_kit as ok
from baselines import make_baseline
from oscar_kit.evaluation import protocol_trials, validation_targets
from oscar_kit.scene import Scene, paper_scene
from oscar_kit.world.layout import PAPER_CAMERA_LAYOUT

FloatArray = npt.NDArray[np.float64]
#: The ranges [m] of the hand-frame sensors read at each collision.
RANGES_M = (0.10, 0.15, 0.20, 0.30)


def blocked(scene: Scene, a: FloatArray, b: FloatArray, radius_m: float = 0.05) -> bool:
    """Whether the segment a-b passes within ``radius_m`` of an obstacle (60 samples)."""
    points = a[None] + np.linspace(0.0, 1.0, 60)[:, None] * (b - a)[None]
    return min(scene.obstacle_distance(p) for p in points) < radius_m


def main(which: str) -> None:
    robot = ok.Oscar6()
    trials, _ = protocol_trials(robot, 0, validation_targets())
    net = None if which == "dls" else ok.ControllerNetwork.load(which)
    tasks: dict[int, ok.ReachTask] = {}
    lookouts: dict[int, list[ok.ReachTask]] = {}
    layouts = [PAPER_CAMERA_LAYOUT.replace(name=f"camera_{r}", range_m=r) for r in RANGES_M]
    in_way, hit, hits, seen_at = [], [], [], []
    for t in trials:
        if t.placement not in tasks:
            rules = ok.ReachRules(mode="hand") if net is None else net.rules
            tasks[t.placement] = ok.ReachTask(robot, paper_scene(t.placement), rules=rules)
        task = tasks[t.placement]
        controller = make_baseline("dls", robot) if net is None else net
        ep = task.rollout(controller, t.start_q, t.target)
        in_way.append(blocked(task.scene, ep.hand[0], t.target))
        hit.append(ep.outcome == "collision")
        if hit[-1]:
            last = ep.hand[-1]
            seen = task.observe(ep.q[-1], t.target, len(ep.q) - 1).sensors_cm
            if net is not None and net.layout.reading == "proximity":
                seen = net.layout.range_cm - seen
            if t.placement not in lookouts:
                lookouts[t.placement] = [
                    ok.ReachTask(robot, task.scene, rules=task.rules.replace(sensors=layout))
                    for layout in layouts
                ]
            seen_at.append(
                [
                    float(np.min(look.observe(ep.q[-1], t.target, 0).sensors_cm))
                    < look.rules.sensors.range_cm
                    for look in lookouts[t.placement]
                ]
            )
            hits.append(
                (
                    100.0 * float(np.linalg.norm(last - t.target)),
                    float(np.min(seen)),
                    len(ep.q) - 1,
                    blocked(task.scene, last, t.target),
                    in_way[-1],
                )
            )
    way, h = np.array(in_way), np.array(hit)
    a = np.array(hits, dtype=np.float64)
    clear = 10.0 if net is None else net.layout.range_cm
    print(f"{which}: {len(h)} trials, collisions {100 * h.mean():.1f}%")
    print(
        f"box in the way of the straight path: {100 * way.mean():.1f}% of trials; collisions "
        f"there {100 * h[way].mean():.1f}%, elsewhere {100 * h[~way].mean():.1f}%"
    )
    print(
        f"of the collisions: box in the way at the start {100 * a[:, 4].mean():.0f}%, between "
        f"hand and target when hit {100 * a[:, 3].mean():.0f}%"
    )
    print(
        f"distance to the target before the hit: median {np.median(a[:, 0]):.1f} cm; smallest "
        f"sensor then: median {np.median(a[:, 1]):.1f} cm, all clear ({clear:g}) "
        f"{100 * (a[:, 1] >= clear - 1e-3).mean():.0f}%; move of the hit: median "
        f"{np.median(a[:, 2]):.0f}"
    )
    share = 100 * np.array(seen_at).mean(axis=0)
    print(
        "seen before the hit by six hand-frame sensors of range "
        + ", ".join(f"{100 * r:.0f} cm: {p:.1f}%" for r, p in zip(RANGES_M, share, strict=True))
    )


if __name__ == "__main__":
    main(sys.argv[1])
