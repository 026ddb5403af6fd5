"""Evolve the avoidance part alone: CMA-ES on a network's sensor weights only (*beyond the
paper*).

Under the ``"proximity"`` reading a clear sensor reads 0. The weights from the sensors then
act only where an obstacle is seen, and changing them leaves every move in free space as it
was. Under the paper's ``"distance"`` reading a clear sensor reads the range (10), so the
same holds if each hidden unit's six sensor weights keep their sum: the search then moves
them only across the all-clear reading. So a reaching network can be given a reflex without
touching its reaching. This script takes a network, frees all 96 sensor-to-hidden weights
(one gene per unit, ``shaped_polish.dense_copy``), optionally turns its sensors to another
layout with the same reading and range (``paper_camera``, ``camera_proximity``: the hand
frame), and adapts only those weights by CMA-ES:

* each generation scores 32 candidates on the same ``TRIALS`` training trials, with a share
  ``BLOCKED`` of them drawn where the box lies in the straight path of the hand;
* the fitness is ``log((d_start + 1) / (d_final + 1)) - PENALTY [collided]``;
* every 10 generations the mean is scored on 500 fixed selection trials (natural draws), and
  the best is kept: within 10 cm without a collision.

Usage: ``python docs/experiments/reflex_polish.py NET.npz LAYOUT SEED GENERATIONS TRIALS
BLOCKED PENALTY OUT.json``; ``docs/recipes.md`` has the runs.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import numpy.typing as npt
from shaped_polish import clearance_cm, dense_copy, save_and_report, search

import oscar_kit as ok
from oscar_kit.evolution.trials import TrialRunner, TrialSet, sample_trials
from oscar_kit.network import decode_neurons
from oscar_kit.reach.rules import OUTCOMES
from oscar_kit.targets import paper_targets
from oscar_kit.world.layout import get_layout

FloatArray = npt.NDArray[np.float64]
COLLISION = OUTCOMES.index("collision")
#: The dense network's gene columns of the six sensor inputs.
SENSOR_GENES = slice(3, 9)


def in_the_way(robot: ok.Oscar6, trials: TrialSet) -> npt.NDArray[np.bool_]:
    """Whether the straight segment from each start hand position to its target passes
    within the hand's radius of the box (60 samples)."""
    start = np.array([robot.hand_position(q) for q in trials.start_q])
    s = np.linspace(0.0, 1.0, 60)
    out = np.zeros(len(trials), dtype=bool)
    for i in range(len(trials)):
        points = start[i] + s[:, None] * (trials.target[i] - start[i])
        placement = np.full(len(s), trials.placement[i])
        out[i] = bool((clearance_cm(points, placement) < 0.0).any())
    return out


def main(argv: list[str]) -> None:
    path, layout, seed, gens = argv[0], argv[1], int(argv[2]), int(argv[3])
    n_trials, share, penalty, out = int(argv[4]), float(argv[5]), float(argv[6]), Path(argv[7])
    start = dense_copy(ok.ControllerNetwork.load(path))
    new = get_layout(layout)
    if (new.reading, new.range_cm) != (start.layout.reading, start.layout.range_cm):
        raise SystemExit("LAYOUT must have the network's reading and range")
    # The reading of clear sensors: each unit's sensor weights may move only across it, so
    # the network in free space stays as it was (no constraint under "proximity": 0).
    clear = np.full(6, 0.0 if new.reading == "proximity" else 1.0 / np.sqrt(6.0))
    meta = {**start.metadata, "sensors": get_layout(layout).to_dict()}
    net = ok.ControllerNetwork(
        start.labels, start.weights, start.stage, meta, start.input_scale, start.output_scale
    )
    robot = ok.Oscar6()
    runner = TrialRunner(robot, net.rules)

    def weights_of(x: FloatArray) -> FloatArray:
        w = np.broadcast_to(net.weights, (len(x), *net.weights.shape)).copy()
        step = x.reshape(len(x), net.weights.shape[0], -1) - w[:, :, SENSOR_GENES]
        step -= (step @ clear)[..., None] * clear
        w[:, :, SENSOR_GENES] += step
        return w

    def matrices(w: FloatArray) -> tuple[FloatArray, FloatArray]:
        w_in, w_out = decode_neurons(np.broadcast_to(net.labels, w.shape), w, net.n_inputs)
        return w_in * net.input_scale, w_out * net.output_scale

    def draw(g: int) -> TrialSet:
        rngs = [np.random.default_rng([seed, 7, g, j]) for j in range(4 * n_trials)]
        pool = sample_trials(robot, paper_targets().train, rngs, runner)
        way = in_the_way(robot, pool)
        n_way = min(round(share * n_trials), int(way.sum()))
        rows = np.concatenate(
            [np.flatnonzero(way)[:n_way], np.flatnonzero(~way)[: n_trials - n_way]]
        )
        return TrialSet(pool.placement[rows], pool.start_q[rows], pool.target[rows])

    def loss(x: FloatArray, trials: TrialSet) -> FloatArray:
        p, n = len(x), len(trials)
        w_in, w_out = matrices(weights_of(x))
        rows, tiled = np.repeat(np.arange(p), n), np.tile(np.arange(n), p)
        batch = TrialSet(trials.placement[tiled], trials.start_q[tiled], trials.target[tiled])
        res = runner.run_matrices(w_in[rows], w_out[rows], batch, "primary")
        f = np.log((res.start_distance_cm + 1.0) / (res.final_distance_cm + 1.0))
        f = f - penalty * (res.outcome == COLLISION)
        return -f.reshape(p, n).mean(axis=1)

    rngs = [np.random.default_rng([seed, 6, i]) for i in range(500)]
    select = sample_trials(robot, paper_targets().train, rngs, runner)

    def select_score(x: FloatArray) -> tuple[float, float]:
        w_in, w_out = matrices(weights_of(x[None, :]))
        res = runner.run_matrices(w_in[0], w_out[0], select, "primary")
        hit = res.outcome == COLLISION
        return float(np.mean((res.final_distance_cm < 10.0) & ~hit)), float(np.mean(hit))

    x0 = net.weights[:, SENSOR_GENES].ravel().copy()
    score, x, generation, t0 = search(x0, 0.5, seed, gens, draw, loss, select_score)
    kept = ok.ControllerNetwork(
        net.labels,
        weights_of(x[None, :])[0],
        "primary",
        meta,
        net.input_scale,
        net.output_scale,
    )
    report = {"path": path, "layout": layout, "best_gen": generation, "select": score}
    save_and_report(kept, net, out, report, t0)


if __name__ == "__main__":
    main(sys.argv[1:])
