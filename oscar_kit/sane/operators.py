"""The genetic operators of Hierarchical SANE, one function each (design §6).

Every function takes explicit inputs and a ``numpy.random.Generator`` and returns new arrays;
nothing is modified in place.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


def ranking(fitness: FloatArray) -> IntArray:
    """Indices sorted best first; NaN (a failed evaluation) ranks below every number.

    Ties keep index order (a stable sort), so the ranking is deterministic.
    """
    keyed = np.where(np.isnan(fitness), -np.inf, fitness)
    return np.argsort(-keyed, kind="stable")


def neuron_fitness(
    blueprints: IntArray, network_fitness: FloatArray, n_neurons: int, top_k: int
) -> FloatArray:
    """Each neuron's fitness: the mean score of the best ``top_k`` networks it took part in.

    A neuron in no network gets ``min(0, worst finite network score)``: design §6's "0 if none"
    assumes scores of at least 0 (where 0 is the bottom); the reach score is negative when the
    hand ends farther away than it started, and an unevaluated neuron must not outrank every
    neuron that took part in such a network. A neuron used twice by one network counts that
    network once. A failed (NaN) network counts as -inf.
    """
    n_networks = len(blueprints)
    # The distinct (network, neuron) memberships, grouped by neuron, best network first.
    pairs = np.unique(np.arange(n_networks)[:, None] * n_neurons + blueprints)
    network, neuron = pairs // n_neurons, pairs % n_neurons
    scores = np.where(np.isnan(network_fitness), -np.inf, network_fitness)[network]
    order = np.lexsort((-scores, neuron))
    neuron, scores = neuron[order], scores[order]
    rank = np.arange(len(neuron)) - np.searchsorted(neuron, neuron, side="left")
    k = min(top_k, n_networks)
    counts = np.minimum(np.bincount(neuron, minlength=n_neurons), k)
    # Sum each neuron's best k in order, best first (as a column sum would).
    total = np.zeros(n_neurons)
    for r in range(k):
        at = rank == r
        total[neuron[at]] += scores[at]
    finite = network_fitness[np.isfinite(network_fitness)]
    unused = min(0.0, float(finite.min())) if finite.size else 0.0
    return np.where(counts > 0, total / np.maximum(counts, 1), unused)


def choose_mates(n_top: int, rng: np.random.Generator) -> IntArray:
    """For ranks ``0..n_top-1``, the rank of each one's mate.

    Rank ``i > 0`` mates with a random higher-ranked member (rank < i); the best (rank 0) mates
    with a random other member of the top.
    """
    mates = np.empty(n_top, dtype=np.int64)
    mates[0] = rng.integers(1, n_top)
    for i in range(1, n_top):
        mates[i] = rng.integers(0, i)
    return mates


def one_point_crossover(
    a: np.ndarray, b: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, int]:
    """The child ``a[:c] + b[c:]`` for a random cut ``c`` in ``1..len-1``, and ``c``."""
    cut = int(rng.integers(1, a.shape[0]))
    return np.concatenate([a[:cut], b[cut:]]), cut


def mutate_weights(
    weights: FloatArray, rate: float, flip_fraction: float, rng: np.random.Generator
) -> FloatArray:
    """Each weight mutates with probability ``rate``: a sign flip (share ``flip_fraction``) or
    the addition of N(0, 1)."""
    hit = rng.random(weights.shape) < rate
    flip = rng.random(weights.shape) < flip_fraction
    noise = rng.standard_normal(weights.shape)
    out = weights.copy()
    out[hit & flip] = -weights[hit & flip]
    out[hit & ~flip] = weights[hit & ~flip] + noise[hit & ~flip]
    return out


def mutate_labels(
    labels: IntArray, rate: float, n_units: int, rng: np.random.Generator
) -> IntArray:
    """Each label becomes a new random unit with probability ``rate``."""
    hit = rng.random(labels.shape) < rate
    fresh = rng.integers(0, n_units, size=labels.shape)
    return np.where(hit, fresh, labels)


def repoint(
    blueprints: IntArray, rate: float, n_neurons: int, rng: np.random.Generator
) -> IntArray:
    """Each pointer points at a random neuron instead with probability ``rate``."""
    hit = rng.random(blueprints.shape) < rate
    fresh = rng.integers(0, n_neurons, size=blueprints.shape)
    return np.where(hit, fresh, blueprints)


__all__ = [
    "choose_mates",
    "mutate_labels",
    "mutate_weights",
    "neuron_fitness",
    "one_point_crossover",
    "ranking",
    "repoint",
]
