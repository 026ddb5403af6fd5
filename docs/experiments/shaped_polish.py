"""Does a fitness that rewards clearance teach the polish to avoid? (*beyond the paper*)

A prototype of the polish stage (``oscar_kit.evolution.polish``: CMA-ES on an evolved
network's gene weights, 32 candidates on the same 200 training trials per generation, the
mean scored on 500 selection trials every 10 generations), with this fitness per trial:

    log((d_start + 1) / (d_final + 1)) - penalty [collided] - lam max(0, 1 - c_min / c0)

``c_min`` is the smallest clearance [cm] between the hand sphere and the trial's box over the
positions the hand visited (0 for a collision). The trainer knows the scene; the network still
reads only its inputs. ``dense`` first rewrites the network with one gene per unit, so every
input-hidden and hidden-output weight is free (the connections SANE chose no longer limit it).

Usage: ``python docs/experiments/shaped_polish.py NET.npz SEED GENERATIONS TRIALS PENALTY LAM
C0_CM OUT.json [dense]``; it prints the selection score every 10 generations, then the kept
network's validation protocol (it also writes ``OUT.npz``). About 0.3 s a generation with the
paper's sensors, 1-2 s with other layouts (numpy forward pass). ``docs/recipes.md`` has the
table of runs.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cma
import numpy as np
import numpy.typing as npt

import oscar_kit as ok
from oscar_kit.controller import decode_actions
from oscar_kit.evaluation import validation_targets
from oscar_kit.evolution.trials import TrialRunner, TrialSet, sample_trials
from oscar_kit.network import decode_neurons, forward
from oscar_kit.reach.engine import Lockstep
from oscar_kit.reach.results import BatchResult
from oscar_kit.reach.rules import OUTCOMES, ReachRules
from oscar_kit.rollout import BatchedBackend
from oscar_kit.rollout.evaluate import evaluate_networks
from oscar_kit.scene import paper_placements
from oscar_kit.targets import paper_targets

FloatArray = npt.NDArray[np.float64]
COLLISION = OUTCOMES.index("collision")
PLACEMENTS = paper_placements()
CENTER = np.array([p.center for p in PLACEMENTS])
HALF = np.array([p.size_m / 2 for p in PLACEMENTS])
YAW = np.radians([p.azimuth_deg for p in PLACEMENTS])
HAND_RADIUS_M = 0.05


def clearance_cm(hand: FloatArray, placement: npt.NDArray[np.int64]) -> FloatArray:
    """Distance [cm] from each hand sphere's surface to its placement's box (yawed cube)."""
    d = hand - CENTER[placement]
    c, s = np.cos(YAW[placement]), np.sin(YAW[placement])
    local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)
    outside = np.maximum(np.abs(local) - HALF[placement][:, None], 0.0)
    return 100.0 * (np.linalg.norm(outside, axis=1) - HAND_RADIUS_M)


def rollout(
    backend: BatchedBackend, rules: ReachRules, w_in: FloatArray, w_out: FloatArray, ts: TrialSet
) -> tuple[BatchResult, FloatArray]:
    """Network *i* on trial *i* (the step loop, numpy's forward pass) and each trial's
    smallest clearance [cm]."""
    trials = Lockstep(backend.world, rules, ts.start_q, ts.target, ts.placement)
    smallest = np.full(len(ts), np.inf)
    while trials.running:
        seen = trials.inputs()
        r = seen.trial
        smallest[r] = np.minimum(smallest[r], clearance_cm(seen.hand, ts.placement[r]))
        stop, dq = decode_actions(forward(w_in[r], w_out[r], seen.vector), rules.step_limit_rad)
        trials.step(stop, dq)
    result = trials.result()
    smallest[np.asarray(result.outcome) == COLLISION] = 0.0
    return result, smallest


def dense_copy(net: ok.ControllerNetwork) -> ok.ControllerNetwork:
    """The same network with one gene per unit: every weight of the 9-16-7 net is free."""
    a, b = decode_neurons(net.labels, net.weights, net.n_inputs)
    d = ok.ControllerNetwork.from_matrices(a, b, net.stage, dict(net.metadata))
    return ok.ControllerNetwork(
        d.labels, d.weights, net.stage, dict(net.metadata), net.input_scale, net.output_scale
    )


def search(
    x0: FloatArray,
    sigma: float,
    seed: int,
    gens: int,
    draw: Callable[[int], TrialSet],
    loss: Callable[[FloatArray, TrialSet], FloatArray],
    select_score: Callable[[FloatArray], tuple[float, float]],
) -> tuple[tuple[float, float], FloatArray, int, float]:
    """CMA-ES from ``x0`` (32 candidates a generation on the trials ``draw(g)``); every 10
    generations its mean is scored by ``select_score`` and the best kept. Returns the kept
    score, point and generation (0: the start), and the start time."""
    es = cma.CMAEvolutionStrategy(x0, sigma, {"seed": seed + 1, "popsize": 32, "verbose": -9})
    best = (select_score(x0), x0.copy(), 0)
    print("start", best[0], flush=True)
    t0 = time.time()
    for g in range(gens):
        trials = draw(g)
        x = np.array(es.ask())
        es.tell(list(x), list(loss(x, trials)))
        if (g + 1) % 10 == 0:
            s = select_score(np.asarray(es.mean))
            if s[0] > best[0][0]:
                best = (s, np.asarray(es.mean).copy(), g + 1)
            print(g + 1, s, f"{time.time() - t0:.0f}s", flush=True)
    return best[0], best[1], best[2], t0


def save_and_report(
    kept: ok.ControllerNetwork,
    start: ok.ControllerNetwork,
    out: Path,
    report: dict[str, object],
    t0: float,
) -> None:
    """Save the kept network beside ``out`` and write ``report`` with both networks'
    validation protocol (within 10 cm, collisions [, mean distance])."""
    kept.save(out.with_suffix(".npz"))
    val = evaluate_networks(kept, targets=validation_targets(), seed=0)
    val0 = evaluate_networks(start, targets=validation_targets(), seed=0)
    report = {
        **report,
        "validation_start": [val0.pct_within_10cm, val0.pct_collision],
        "validation": [val.pct_within_10cm, val.pct_collision, val.mean_final_distance_cm],
        "wall_s": time.time() - t0,
    }
    print(json.dumps(report), flush=True)
    out.write_text(json.dumps(report))


def main(argv: list[str]) -> None:
    path, seed, gens, n_trials = argv[0], int(argv[1]), int(argv[2]), int(argv[3])
    penalty, lam, c0, out = float(argv[4]), float(argv[5]), float(argv[6]), Path(argv[7])
    net = ok.ControllerNetwork.load(path)
    if len(argv) > 8 and argv[8] == "dense":
        net = dense_copy(net)
    robot = ok.Oscar6()
    runner = TrialRunner(robot, net.rules)
    backend = BatchedBackend(robot, kernel="compiled", fused=False)
    labels = net.labels

    def matrices(w: FloatArray) -> tuple[FloatArray, FloatArray]:
        w_in, w_out = decode_neurons(np.broadcast_to(labels, w.shape), w, net.n_inputs)
        return w_in * net.input_scale, w_out * net.output_scale

    def loss(candidates: FloatArray, trials: TrialSet) -> FloatArray:
        p, n = len(candidates), len(trials)
        w_in, w_out = matrices(candidates.reshape(p, *net.weights.shape))
        rows, tiled = np.repeat(np.arange(p), n), np.tile(np.arange(n), p)
        ts = TrialSet(trials.placement[tiled], trials.start_q[tiled], trials.target[tiled])
        res, smallest = rollout(backend, net.rules, w_in[rows], w_out[rows], ts)
        d0, d = np.asarray(res.start_distance_cm), np.asarray(res.final_distance_cm)
        f = np.log((d0 + 1.0) / (d + 1.0)) - penalty * (np.asarray(res.outcome) == COLLISION)
        f = f - lam * np.maximum(0.0, 1.0 - smallest / c0)
        return -f.reshape(p, n).mean(axis=1)

    rngs = [np.random.default_rng([seed, 6, i]) for i in range(500)]
    select = sample_trials(robot, paper_targets().train, rngs, runner)

    def select_score(w: FloatArray) -> tuple[float, float]:
        w_in, w_out = matrices(w.reshape(1, *net.weights.shape))
        res = runner.run_matrices(w_in[0], w_out[0], select, "primary")
        hit = res.outcome == COLLISION
        return float(np.mean((res.final_distance_cm < 10.0) & ~hit)), float(np.mean(hit))

    def draw(g: int) -> TrialSet:
        rngs = [np.random.default_rng([seed, 7, g, j]) for j in range(n_trials)]
        return sample_trials(robot, paper_targets().train, rngs, runner)

    score, x, generation, t0 = search(
        net.weights.ravel().copy(), 0.3, seed, gens, draw, loss, select_score
    )
    kept = ok.ControllerNetwork(
        labels,
        x.reshape(net.weights.shape),
        "primary",
        dict(net.metadata),
        net.input_scale,
        net.output_scale,
    )
    report = {"path": path, "best_gen": generation, "select": score, "penalty": penalty}
    save_and_report(kept, net, out, {**report, "lam": lam, "c0_cm": c0}, t0)


if __name__ == "__main__":
    main(sys.argv[1:])
