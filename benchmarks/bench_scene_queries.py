"""Sensor readings and obstacle distances on a generated benchmark's scenes, side by side.

Run: ``python benchmarks/bench_scene_queries.py [--hands N] [--repeat R]``. On the training
scenes of ``mixed-v1`` (boxes, cylinders, spheres and meshes), with hands drawn around the
obstacles as an evolution's trials meet them, it times in one run:

* the six hand sensors read the way they were before (every obstacle that is not a box cast
  with trimesh one hand at a time, every ray), against :meth:`BatchSensors.read_cm` (all rays
  of a scene in one call, only those that can reach the obstacle's bounds within the range);
* the target check of the trial sampler: the nearest obstacle's distance measured for every
  obstacle, against :meth:`Scene.obstacle_distance` (nearest bounds first).

It checks that both sides give the same numbers and prints the ratios; a benchmark, not a
test (``tests/test_sensors.py`` and ``tests/test_scene.py`` hold the equalities).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--hands", type=int, default=2000, help="hand positions")
    parser.add_argument("--repeat", type=int, default=3, help="timings per side (best kept)")
    args = parser.parse_args()

    from oscar_kit.scene import Scene
    from oscar_kit.scene_gen import load_benchmark
    from oscar_kit.world.sensors import SENSOR_DIRECTIONS, BatchSensors, ray_mesh_distance

    scenes = list(load_benchmark("mixed-v1").train)
    rng = np.random.default_rng(0)
    scene = rng.integers(0, len(scenes), args.hands)
    # Hands in the targets' reach space (a 0.2-1.0 m shell in front of the arm, 0-1 m high).
    radius = rng.uniform(0.2, 1.0, args.hands)
    azimuth = rng.uniform(-math.pi / 2, math.pi / 2, args.hands)
    hands = np.stack(
        [radius * np.cos(azimuth), radius * np.sin(azimuth), rng.uniform(0.0, 1.0, args.hands)],
        axis=1,
    )
    sensors = BatchSensors(scenes)
    # The boxes and the floor are read as now; the other solids are cast as before.
    boxes_only = BatchSensors(
        [Scene([o for o in s.obstacles if o.pose is not None], floor=s.floor) for s in scenes]
    )

    def before() -> np.ndarray:
        best = boxes_only.distances_m(hands, scene)
        for row in range(len(hands)):
            origins = hands[row] + sensors.hand_radius_m * SENSOR_DIRECTIONS
            for _, obstacle in sensors.boxes.meshes[scene[row]]:
                best[row] = np.minimum(
                    best[row], ray_mesh_distance(origins, SENSOR_DIRECTIONS, obstacle)
                )
        return np.minimum(best * 100.0, sensors.range_cm)

    def after() -> np.ndarray:
        return sensors.read_cm(hands, scene)

    def exact_nearest() -> list[float]:
        return [
            min(float(o.distance(h[None])[0]) for o in scenes[s].obstacles)
            for h, s in zip(hands, scene, strict=True)
        ]

    def nearest() -> list[float]:
        return [scenes[s].obstacle_distance(h) for h, s in zip(hands, scene, strict=True)]

    def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
        best, out = math.inf, None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            out = fn()
            best = min(best, time.perf_counter() - t0)
        return best, out

    t_before, r_before = timed(before)
    t_after, r_after = timed(after)
    np.testing.assert_array_equal(r_before, r_after)
    t_exact, d_exact = timed(exact_nearest)
    t_near, d_near = timed(nearest)
    if d_exact != d_near:
        raise SystemExit("obstacle distances differ")
    seen = int(((r_after > 0) & (r_after < sensors.range_cm)).sum())
    print(
        json.dumps(
            {
                "scenes": len(scenes),
                "hands": args.hands,
                "rays_seeing_something": seen,
                "sensors_before_s": t_before,
                "sensors_now_s": t_after,
                "sensors_speedup": t_before / t_after,
                "nearest_obstacle_every_obstacle_s": t_exact,
                "nearest_obstacle_now_s": t_near,
                "nearest_obstacle_speedup": t_exact / t_near,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
