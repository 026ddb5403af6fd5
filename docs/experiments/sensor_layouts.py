"""Which sensor layout sees the collisions of the whole arm? The measurement behind ``arm``.

The blind DLS baseline runs the full-arm test protocol (587 trials, seed 0). For every trial
that ends in a collision, each candidate layout is read at the last configuration before the
move that hit (the arm's final configuration): a collision counts as *seen* if any of the
layout's sensors reads less than its range there, so that a controller reading that layout
could have known. The same is measured over every move of every trial as the share of moves
whose readings are not all clear (how often the sensors have something to say), and over the
contacts as which body was hit.

Run: ``python docs/experiments/sensor_layouts.py`` (about a minute). Prints one JSON object.
"""

from __future__ import annotations

import collections
import json

import numpy as np

import oscar_kit as ok
from baselines import DLSController
from oscar_kit.world import World
from oscar_kit.world.layout import ACROSS_FOUR, WORLD_SIX, SensorLayout, SensorSite

HAND = SensorSite("hand", "hand")
CANDIDATES = {
    "paper": SensorLayout("paper", (HAND,)),
    "forearm": SensorLayout(
        "forearm", (HAND, SensorSite("forearm", "link3", 0.0, ACROSS_FOUR, "body"))
    ),
    "forearm+wrist": SensorLayout(
        "forearm+wrist",
        (
            HAND,
            SensorSite("forearm", "link3", 0.0, ACROSS_FOUR, "body"),
            SensorSite("wrist", "link3", 0.9, ACROSS_FOUR, "body"),
        ),
    ),
    "forearm x3": SensorLayout(
        "forearm x3",
        (
            HAND,
            SensorSite("forearm_a", "link3", -0.5, ACROSS_FOUR, "body"),
            SensorSite("forearm_b", "link3", 0.3, ACROSS_FOUR, "body"),
            SensorSite("wrist", "link3", 0.9, ACROSS_FOUR, "body"),
        ),
    ),
    "forearm+wrist+upper arm": SensorLayout(
        "forearm+wrist+upper arm",
        (
            HAND,
            SensorSite("forearm", "link3", 0.0, ACROSS_FOUR, "body"),
            SensorSite("wrist", "link3", 0.9, ACROSS_FOUR, "body"),
            SensorSite("upper_arm", "link2", 0.0, ACROSS_FOUR, "body"),
        ),
    ),
    "arm": None,
    "elbow+forearm world axes": SensorLayout(
        "elbow+forearm world axes",
        (
            HAND,
            SensorSite("forearm", "link3", 0.0, WORLD_SIX, "world"),
            SensorSite("elbow", "link3", -1.0, WORLD_SIX, "world"),
        ),
    ),
}


def main() -> None:
    from oscar_kit.world.layout import LAYOUTS

    CANDIDATES["arm"] = LAYOUTS["arm"]
    robot = ok.Oscar6()
    report = ok.evaluate(DLSController(robot), mode="full_arm", seed=0, keep_episodes=True)
    episodes = report.episodes
    world = World(robot, ok.paper_scenes())
    contacts = world.contacts("full_arm")
    hit_bodies: collections.Counter[str] = collections.Counter()
    for ep in episodes:
        if ep.outcome == "collision":
            for c in ep.contacts:
                hit_bodies[c.body] += 1
    out: dict[str, object] = {
        "trials": len(episodes),
        "collisions": sum(ep.outcome == "collision" for ep in episodes),
        "bodies_hit": dict(hit_bodies.most_common()),
        "layouts": {},
    }
    for name, layout in CANDIDATES.items():
        assert layout is not None
        sensors = world.layout_sensors(layout)
        seen = 0
        n_coll = 0
        moves_alert = 0
        moves_total = 0
        for ep in episodes:
            scene = np.full(len(ep.q), ep.placement, dtype=np.int64)
            poses = contacts.body_poses(np.asarray(ep.q))
            read = sensors.read_cm(poses.rotation, poses.translation, poses.half_axis, scene)
            alert = (read < layout.range_cm).any(axis=1)
            moves_alert += int(alert.sum())
            moves_total += len(alert)
            if ep.outcome == "collision":
                n_coll += 1
                seen += bool(alert[-1])
        out["layouts"][name] = {  # type: ignore[index]
            "inputs": layout.n_inputs,
            "pct_collisions_seen_before_the_hit": 100.0 * seen / max(n_coll, 1),
            "pct_moves_with_a_reading": 100.0 * moves_alert / max(moves_total, 1),
        }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
