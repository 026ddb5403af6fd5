"""Seeded networks and trials for the rollout tests and benchmarks.

Why: equivalence tests and speed benchmarks need networks that exercise every outcome. Two
kinds:

* :func:`random_networks` — SANE's initial population (design §6): 16 hidden neurons × 12 genes,
  labels uniform over the 16 units, weights N(0, 2²). Most stop or wander off early.
* :func:`moving_networks` — the same plus a hand-made reaching bias, so that trials last and
  reach obstacles, limits and the floor. Without biases in the net, a hidden unit fed by the
  six sensors (10 cm each when clear) is a constant "on" unit; it drives the magnitude units to
  full steps and holds the override unit off. Pairs of steep units on the target offset (seen
  in the camera frame, :class:`oscar_kit.controller.Observation`) give each joint the sign of
  a direct-path move, as the DLS baseline's step would have for an arm with a bent elbow: joint
  1 moves the hand along the camera's y axis, joint 3 along its x axis, and joint 2 along x and
  z. Small random genes on top keep the population diverse.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from oscar_kit.evaluation import protocol_trials
from oscar_kit.network import N_HIDDEN, decode_neurons
from oscar_kit.robot import Oscar6
from oscar_kit.rollout.base import TrialBatch
from oscar_kit.targets import paper_targets

FloatArray = npt.NDArray[np.float64]

#: Genes per SANE neuron (design §6).
GENES = 12
#: Input weight of the direction units of :func:`moving_networks` [1/cm].
STEEPNESS = 2.0


def random_networks(
    rng: np.random.Generator, n: int, weight_sd: float = 2.0
) -> tuple[FloatArray, FloatArray]:
    """``n`` SANE-initial networks as matrices ``(n, 16, 9)`` and ``(n, 7, 16)``."""
    labels = rng.integers(0, N_HIDDEN, size=(n, N_HIDDEN, GENES))
    weights = rng.normal(0.0, weight_sd, size=(n, N_HIDDEN, GENES))
    return decode_neurons(labels, weights)


def moving_networks(
    rng: np.random.Generator, n: int, noise_sd: float = 0.1
) -> tuple[FloatArray, FloatArray]:
    """``n`` networks that move (see the module docstring), as weight matrices."""
    w_in, w_out = random_networks(rng, n, weight_sd=noise_sd)
    # Hidden unit 0 is always on (clear sensors read 10 cm): full steps, never stop.
    w_in[:, 0, 3:9] += 1.0
    w_out[:, 1:6:2, 0] += 6.0
    w_out[:, 6, 0] -= 8.0
    # Units 1-6, pairs of steep units on camera-frame offset combinations: joint 1 follows
    # the lateral (y) offset, joint 2 the sum and joint 3 the difference of the offsets across
    # (x) and along (z) the forearm.
    for pair, (combo, joint) in enumerate(
        [((0.0, 1.0, 0.0), 0), ((1.0, 0.0, 1.0), 1), ((1.0, 0.0, -1.0), 2)]
    ):
        up, down = 1 + 2 * pair, 2 + 2 * pair
        w_in[:, up, 0:3] += STEEPNESS * np.array(combo)
        w_in[:, down, 0:3] -= STEEPNESS * np.array(combo)
        w_out[:, 2 * joint, up] += 1.0
        w_out[:, 2 * joint, down] -= 1.0
    return w_in, w_out


def protocol_batch(robot: Oscar6, seed: int = 0) -> TrialBatch:
    """The test-protocol trials of design §5 (50 test targets × valid placements) as a batch."""
    trials, _ = protocol_trials(robot, seed)
    return TrialBatch.from_trials(trials)


def single_scene_batch(robot: Oscar6, n: int, placement: int = 2, seed: int = 0) -> TrialBatch:
    """``n`` trials in one paper scene: training targets valid there, seeded starts."""
    trials, _ = protocol_trials(robot, seed, targets=paper_targets().train, placements=[placement])
    reps = -(-n // max(1, len(trials)))
    batch = TrialBatch.from_trials(trials)
    return TrialBatch.concatenate([batch] * reps).take(slice(0, n))


__all__ = [
    "GENES",
    "moving_networks",
    "protocol_batch",
    "random_networks",
    "single_scene_batch",
]
