"""Hierarchical SANE: symbiotic evolution of neurons and network blueprints.

Moriarty, D. E. & Miikkulainen, R. (1996). "Efficient reinforcement learning through symbiotic
evolution." Machine Learning 22:11-32 (SANE); Moriarty & Miikkulainen (1996). "Hierarchical
evolution of neural networks." Technical Report AI96-242, UT Austin (the blueprint level); as
used for the OSCAR-6 arm in Moriarty & Miikkulainen (1996), "Evolving obstacle avoidance
behavior in a robot arm", SAB-96. The operators and rates follow design §6.

Two populations evolve together. A neuron is a list of (label, weight) genes that connect one
hidden unit to inputs and outputs; a blueprint is a list of pointers to neurons, i.e. one
network's hidden layer. Each generation every blueprint's network is evaluated once; blueprints
are scored by their network, neurons by the mean of the best five networks they took part in;
both populations then breed, the top 20% mating with higher-ranked partners and their children
replacing the worst 40%.

Neurons live in fixed slots: children overwrite the slots of the worst neurons, so a blueprint's
pointer keeps meaning the same neuron unless that neuron was replaced.

The interface is ask/tell: ``ask(state)`` gives the generation's genomes (each blueprint's
hidden neurons as (label, weight) genes), ``tell(state, fitness, rng)`` returns the next state;
a NaN fitness is a failed evaluation and ranks below every number. SANE knows only labels, not
what they connect: turning genomes into weight matrices is the network's business
(:func:`oscar_kit.network.decode_neurons`, which knows which labels are inputs).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument
from oscar_kit.sane.operators import (
    choose_mates,
    mutate_labels,
    mutate_weights,
    neuron_fitness,
    one_point_crossover,
    ranking,
    repoint,
)
from oscar_kit.sane.params import SANEParams
from oscar_kit.sane.state import SANEState

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class GenomeBatch:
    """The genomes of one generation, one network (blueprint) each.

    Attributes:
        labels: Gene labels of each network's hidden neurons, (n_blueprints, n_hidden, n_genes).
        weights: Gene weights, same shape.
    """

    labels: IntArray
    weights: FloatArray

    def __len__(self) -> int:
        return len(self.labels)


@dataclass(frozen=True)
class Generation:
    """What a ``run`` callback receives after each generation."""

    generation: int
    fitness: FloatArray
    best_index: int
    state: SANEState
    networks: GenomeBatch


class HierarchicalSANE:
    """Hierarchical SANE with the parameters ``params`` (defaults of the reach task).

    Args:
        params: Sizes and rates (``n_units`` is how many distinct labels a gene can have).
    """

    def __init__(self, params: SANEParams | None = None) -> None:
        self.params = SANEParams() if params is None else params

    # ------------------------------------------------------------------ ask / tell
    def init(self, rng: np.random.Generator) -> SANEState:
        """A random first generation: labels uniform over the units, weights N(0, std²),
        each blueprint ``n_hidden`` distinct neurons."""
        p = self.params
        labels = rng.integers(0, p.n_units, size=(p.n_neurons, p.n_genes))
        weights = rng.normal(0.0, p.init_weight_std, size=(p.n_neurons, p.n_genes))
        blueprints = np.stack(
            [rng.choice(p.n_neurons, size=p.n_hidden, replace=False) for _ in range(p.n_blueprints)]
        )
        return SANEState(
            labels.astype(np.int64),
            weights,
            blueprints.astype(np.int64),
            0,
            np.zeros(p.n_neurons),
            np.zeros(p.n_blueprints),
        )

    def ask(self, state: SANEState) -> GenomeBatch:
        """The genomes of ``state``'s blueprints (deterministic: no randomness needed)."""
        labels = state.neuron_labels[state.blueprints]
        weights = state.neuron_weights[state.blueprints]
        return GenomeBatch(labels, weights)

    def tell(self, state: SANEState, fitness: npt.ArrayLike, rng: np.random.Generator) -> SANEState:
        """The next generation, given each blueprint's network fitness (NaN = failure)."""
        p = self.params
        f = np.asarray(fitness, dtype=np.float64)
        if f.shape != (p.n_blueprints,):
            raise InvalidArgument(
                f"fitness must have shape ({p.n_blueprints},) (one per blueprint), got {f.shape}"
            )
        if np.any(np.isinf(f)):
            raise InvalidArgument("fitness must be finite or NaN (NaN marks a failed evaluation)")
        nf = neuron_fitness(state.blueprints, f, p.n_neurons, p.neuron_fitness_top_k)
        labels, weights, children_of = self._breed_neurons(state, nf, rng)
        blueprints = self._breed_blueprints(state, f, children_of, rng)
        return SANEState(labels, weights, blueprints, state.generation + 1, nf, f)

    def _breed_neurons(
        self, state: SANEState, nf: FloatArray, rng: np.random.Generator
    ) -> tuple[IntArray, FloatArray, dict[int, list[int]]]:
        p = self.params
        order = ranking(nf)
        n_top, n_rep = p.n_top(p.n_neurons), p.n_replace(p.n_neurons)
        labels = state.neuron_labels.copy()
        weights = state.neuron_weights.copy()
        slots = order[p.n_neurons - n_rep :]
        mates = choose_mates(n_top, rng)
        # Each breeder's cut and coin, drawn in the order one_point_crossover and the copy's
        # coin draw them; the children are then assembled as arrays.
        first = order[:n_top]
        second = order[mates]
        cuts = np.empty(n_top, dtype=np.int64)
        coins = np.empty(n_top, dtype=np.int64)
        for rank in range(n_top):
            cuts[rank] = rng.integers(1, p.n_genes)
            coins[rank] = rng.integers(2)
        from_a = np.arange(p.n_genes)[None, :] < cuts[:, None]
        old_l, old_w = state.neuron_labels, state.neuron_weights
        crossed_l = np.where(from_a, old_l[first], old_l[second])
        crossed_w = np.where(from_a, old_w[first], old_w[second])
        copy_a = (coins == 0)[:, None]
        copied_l = np.where(copy_a, old_l[first], old_l[second])
        copied_w = np.where(copy_a, old_w[first], old_w[second])
        # Children in the order crossed, copied per breeder, into the worst slots.
        child_l = np.stack([crossed_l, copied_l], axis=1).reshape(-1, p.n_genes)[:n_rep]
        child_w = np.stack([crossed_w, copied_w], axis=1).reshape(-1, p.n_genes)[:n_rep]
        made = len(child_l)
        labels[slots[:made]] = child_l
        weights[slots[:made]] = child_w
        children_of: dict[int, list[int]] = {}
        for c in range(made):
            slot = int(slots[c])
            children_of.setdefault(int(first[c // 2]), []).append(slot)
            children_of.setdefault(int(second[c // 2]), []).append(slot)
        # The paper's SANE mutates every neuron below the breeders in place; "offspring"
        # mutates only the children just made, so kept networks stay intact.
        below = order[n_top:] if p.neuron_mutation == "below_top" else np.sort(slots[:made])
        weights[below] = mutate_weights(
            weights[below], p.weight_mutation_rate, p.sign_flip_fraction, rng
        )
        labels[below] = mutate_labels(labels[below], p.label_mutation_rate, p.n_units, rng)
        return labels, weights, children_of

    def _breed_blueprints(
        self,
        state: SANEState,
        f: FloatArray,
        children_of: dict[int, list[int]],
        rng: np.random.Generator,
    ) -> IntArray:
        p = self.params
        order = ranking(f)
        n_top, n_rep = p.n_top(p.n_blueprints), p.n_replace(p.n_blueprints)
        parents = state.blueprints
        blueprints = parents.copy()
        rows = order[p.n_blueprints - n_rep :]
        mates = choose_mates(n_top, rng)
        bred = np.zeros(p.n_neurons, dtype=bool)
        bred[list(children_of)] = True
        made = 0
        for rank in range(n_top):
            a, b = parents[order[rank]], parents[order[mates[rank]]]
            crossed, _ = one_point_crossover(a, b, rng)
            copied = a if rng.integers(2) == 0 else b
            for child in (crossed, copied):
                if made == n_rep:
                    break
                child = child.copy()
                # Only pointers to a neuron that bred draw (in pointer order).
                for j in np.flatnonzero(bred[child]).tolist():
                    kids = children_of[int(child[j])]
                    if rng.random() < p.redirect_rate:
                        child[j] = kids[int(rng.integers(len(kids)))]
                child[int(rng.integers(p.n_hidden))] = rng.integers(p.n_neurons)
                blueprints[rows[made]] = child
                made += 1
        below = order[n_top:]
        blueprints[below] = repoint(blueprints[below], p.blueprint_mutation_rate, p.n_neurons, rng)
        return blueprints

    # ------------------------------------------------------------------ loop
    def run(
        self,
        evaluate: Callable[[GenomeBatch, int], npt.ArrayLike],
        generations: int,
        seed: int,
        *,
        state: SANEState | None = None,
        callbacks: Sequence[Callable[[Generation], None]] = (),
    ) -> SANEState:
        """Evolve for ``generations`` generations.

        Args:
            evaluate: ``evaluate(genomes, generation) -> fitness`` (one per network).
            generations: Number of generations to run (from ``state``'s generation on).
            seed: Seed of the run; generation ``g`` breeds with
                ``default_rng([seed, g, 1])``, the first population comes from
                ``default_rng([seed, 0, 0])``, so a resumed run repeats an uninterrupted one.
            state: A state to continue from (a fresh population if omitted).
            callbacks: Called with a :class:`Generation` after each generation is evaluated.
        """
        if state is None:
            state = self.init(np.random.default_rng([seed, 0, 0]))
        for _ in range(generations):
            networks = self.ask(state)
            fitness = np.asarray(evaluate(networks, state.generation), dtype=np.float64)
            best = int(ranking(fitness)[0])
            info = Generation(state.generation, fitness, best, state, networks)
            for callback in callbacks:
                callback(info)
            state = self.tell(state, fitness, np.random.default_rng([seed, state.generation, 1]))
        return state


__all__ = ["Generation", "GenomeBatch", "HierarchicalSANE"]
