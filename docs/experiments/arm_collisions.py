"""Where full-arm networks collide, and whether they could have seen it (validation protocol).

For each network, on the full-arm validation protocol (1,153 trials on the first 100 training
targets, under the network's own rules and layout): the bodies its collisions touch, and for
each collision whether the network's own sensors read anything (less than their range) at the
last configuration before the move that hit; split into the hand's six sensors and the rest of
the layout (the arm layout's forearm rings). A collision no sensor sees there is *blind*: a
network that reacts to its inputs cannot have avoided it on that move. The same readings at 15
and 20 cm (those beyond the network's own range) say how many of the blind ones a longer range
would have seen (the sensors' rays are the network's, only longer), and the same layout with a
ring of four more across the upper arm (at its middle, in its frame, as the forearm's rings)
at its own range and at 20 cm (unless the layout has sensors there already); which of the
layout's sites saw each collision. Also: the move of the hit and the hand's distance to the target
there, medians.

Run: ``python docs/experiments/arm_collisions.py NET.npz [NET.npz ...]`` (about a minute a
network). Prints one JSON object (``docs/sensor_layouts.md``).
"""

from __future__ import annotations

import collections
import json
import sys

import numpy as np

import oscar_kit as ok
from oscar_kit.evaluation import validation_targets
from oscar_kit.world import World
from oscar_kit.world.layout import ACROSS_FOUR, SensorSite

#: A ring of four rays across the upper arm, at its middle, in its own frame.
UPPER_ARM_RING = SensorSite("upper_arm", "link2", 0.0, ACROSS_FOUR, "body")

#: Ranges [m] at which the network's own rays are read again at each collision.
LONGER_M = (0.15, 0.20)


def anatomy(path: str) -> dict[str, object]:
    """The collision anatomy of the network saved at ``path`` (see the module docstring)."""
    net = ok.ControllerNetwork.load(path)
    robot = ok.Oscar6()
    report = ok.evaluate(net, robot=robot, targets=validation_targets(), keep_episodes=True)
    layout = net.layout
    world = World(robot, ok.paper_scenes())
    contacts = world.contacts(net.rules.mode)
    # The longer ranges are those beyond the network's own (its own is read as "any").
    longer = [r for r in LONGER_M if r > layout.range_m]
    read = {
        r: world.layout_sensors(layout if r == layout.range_m else layout.replace(range_m=r))
        for r in (layout.range_m, *longer)
    }
    # A layout that already has sensors on the upper arm is not given another ring.
    upper = {}
    if all(s.body != UPPER_ARM_RING.body for s in layout.sites):
        ringed = layout.replace(name="with_upper_arm_ring", sites=(*layout.sites, UPPER_ARM_RING))
        upper = {
            f"any_with_upper_arm_ring_{round(r * 100)}cm": world.layout_sensors(
                ringed.replace(range_m=r)
            )
            for r in sorted({layout.range_m, max(layout.range_m, LONGER_M[-1])})
        }
    hand = len(layout.sites[0].directions)  # the hand's site comes first
    # Each site's columns, in observation order, to say which site saw a collision.
    ends = np.cumsum([len(s.directions) for s in layout.sites])
    columns = {
        s.name: slice(int(e) - len(s.directions), int(e))
        for s, e in zip(layout.sites, ends, strict=True)
    }
    bodies: collections.Counter[str] = collections.Counter()
    seen = {"any": 0, "hand": 0, "rest": 0, **{f"any_{round(r * 100)}cm": 0 for r in longer}}
    by_site = dict.fromkeys(columns, 0)
    seen.update({k: 0 for k in upper})
    moves, distances = [], []
    collisions = [ep for ep in report.episodes if ep.outcome == "collision"]
    for ep in collisions:
        bodies.update({c.body for c in ep.contacts})
        q = np.asarray(ep.q)[-1:]
        poses = contacts.body_poses(q)
        scene = np.full(1, ep.placement, dtype=np.int64)
        for r, sensors in read.items():
            cm = sensors.read_cm(poses.rotation, poses.translation, poses.half_axis, scene)[0]
            near = cm < 100.0 * r
            if r == layout.range_m:
                seen["any"] += bool(near.any())
                seen["hand"] += bool(near[:hand].any())
                seen["rest"] += bool(near[hand:].any())
                for name, cols in columns.items():
                    by_site[name] += bool(near[cols].any())
            else:
                seen[f"any_{round(r * 100)}cm"] += bool(near.any())
        for key, sensors in upper.items():
            cm = sensors.read_cm(poses.rotation, poses.translation, poses.half_axis, scene)[0]
            seen[key] += bool((cm < sensors.layout.range_cm).any())
        moves.append(len(ep.q) - 1)
        distances.append(ep.final_distance_cm)
    n = max(len(collisions), 1)
    return {
        "network": path,
        "sensors": layout.name,
        "trials": len(report.episodes),
        "pct_within_10cm": report.pct_within_10cm,
        "pct_collision": report.pct_collision,
        "trials_touching_body_pct_of_collisions": {
            b: 100.0 * k / n for b, k in bodies.most_common()
        },
        "pct_of_collisions_seen_before_the_hit": {k: 100.0 * v / n for k, v in seen.items()},
        "pct_of_collisions_seen_by_each_site": {k: 100.0 * v / n for k, v in by_site.items()},
        "median_move_of_the_hit": float(np.median(moves)) if moves else None,
        "median_distance_to_target_at_the_hit_cm": float(np.median(distances))
        if distances
        else None,
    }


def main(paths: list[str]) -> None:
    print(json.dumps([anatomy(p) for p in paths], indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
