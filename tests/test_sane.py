"""Hierarchical SANE: each operator, the generation step, determinism and serialisation."""

from __future__ import annotations

import numpy as np
import pytest

from oscar_kit.errors import InvalidArgument, OscarError
from oscar_kit.network import ControllerNetwork, decode_neurons, forward, sigmoid
from oscar_kit.sane import HierarchicalSANE, SANEParams, SANEState
from oscar_kit.sane.operators import (
    choose_mates,
    mutate_labels,
    mutate_weights,
    neuron_fitness,
    one_point_crossover,
    ranking,
    repoint,
)


def test_label_decoding() -> None:
    labels = np.zeros((16, 12), dtype=np.int64)
    weights = np.zeros((16, 12))
    labels[0, :3] = [2, 2, 9]  # neuron 0: input 2 twice (weights add), output 0
    weights[0, :3] = [0.5, 0.25, -1.5]
    labels[1, 0], weights[1, 0] = 15, 3.0  # neuron 1 -> output 6 (override)
    labels[1, 1], weights[1, 1] = 8, 1.0  # input 8 (last sensor) -> neuron 1
    w_in, w_out = decode_neurons(labels, weights)
    assert w_in.shape == (16, 9) and w_out.shape == (7, 16)
    assert w_in[0, 2] == 0.75 and w_out[0, 0] == -1.5
    assert w_out[6, 1] == 3.0 and w_in[1, 8] == 1.0
    assert np.count_nonzero(w_in) == 2 and np.count_nonzero(w_out) == 2
    # Labels 0 in the unused genes (weight 0) add nothing.
    x = np.arange(9, dtype=float)
    hidden = sigmoid(w_in @ x)
    expected = w_out @ hidden
    expected[1:6:2] = sigmoid(expected[1:6:2])
    np.testing.assert_allclose(forward(w_in, w_out, x), expected)
    with pytest.raises(InvalidArgument, match="labels must be in 0..15"):
        decode_neurons(labels + 16, weights)


def test_decoding_sums_repeated_labels_in_gene_order() -> None:
    """Against a plain loop over genes (repeats are the rule: 12 genes over 16 units)."""
    rng = np.random.default_rng(4)
    labels = rng.integers(0, 16, size=(3, 16, 12))
    labels[0] = rng.integers(0, 3, size=(16, 12))  # many triples
    weights = rng.normal(0.0, 2.0, size=(3, 16, 12))
    w_in, w_out = decode_neurons(labels, weights)
    for b in range(3):
        for h in range(16):
            units = [0.0] * 16
            for g in range(12):
                units[labels[b, h, g]] = units[labels[b, h, g]] + weights[b, h, g]
            assert w_in[b, h].tolist() == units[:9]
            assert w_out[b, :, h].tolist() == units[9:]


def test_network_round_trip_is_bit_exact(tmp_path) -> None:
    rng = np.random.default_rng(1)
    net = ControllerNetwork(
        rng.integers(0, 16, (16, 12)), rng.normal(0, 2, (16, 12)), "secondary", {"seed": 1}
    )
    path = net.save(tmp_path / "net.npz")
    back = ControllerNetwork.load(path)
    assert back.stage == "secondary" and back.metadata == {"seed": 1}
    assert np.array_equal(back.labels, net.labels) and np.array_equal(back.weights, net.weights)
    assert back.weights.tobytes() == net.weights.tobytes()
    x = rng.normal(size=(20, 9))
    assert np.array_equal(back.outputs(x), net.outputs(x))
    assert back.step_limit_deg == 1.0


def test_neuron_fitness_is_mean_of_best_five() -> None:
    blueprints = np.array([[0, 1], [0, 2], [0, 1], [0, 2], [0, 1], [0, 3], [3, 3]])
    f = np.array([0.1, 0.9, 0.5, 0.2, 0.7, 0.3, np.nan])
    nf = neuron_fitness(blueprints, f, n_neurons=5, top_k=5)
    # Neuron 0 is in the first six networks: the best five are .9 .7 .5 .3 .2.
    assert nf[0] == pytest.approx(np.mean([0.9, 0.7, 0.5, 0.3, 0.2]))
    assert nf[1] == pytest.approx(np.mean([0.1, 0.5, 0.7]))
    assert nf[2] == pytest.approx(np.mean([0.9, 0.2]))
    assert nf[3] == -np.inf  # took part in a failed network (counted once per network)
    assert nf[4] == 0.0  # in no network


def test_ranking_puts_nan_last_and_is_stable() -> None:
    order = ranking(np.array([0.5, np.nan, 0.9, 0.5, -1.0]))
    assert order.tolist() == [2, 0, 3, 4, 1]


def test_mates_are_higher_ranked() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        mates = choose_mates(10, rng)
        assert 1 <= mates[0] < 10
        assert all(0 <= mates[i] < i for i in range(1, 10))


def test_one_point_crossover() -> None:
    rng = np.random.default_rng(0)
    a, b = np.arange(12), np.arange(100, 112)
    cuts = set()
    for _ in range(200):
        child, cut = one_point_crossover(a, b, rng)
        assert 1 <= cut <= 11
        assert child[:cut].tolist() == a[:cut].tolist() and child[cut:].tolist() == b[cut:].tolist()
        cuts.add(cut)
    assert cuts == set(range(1, 12))


def test_weight_mutation_rates() -> None:
    rng = np.random.default_rng(0)
    w = rng.normal(0, 2, size=(2000, 50))
    m = mutate_weights(w, 0.04, 1 / 21, rng)
    changed = m != w
    flipped = np.isclose(m, -w) & changed
    assert changed.mean() == pytest.approx(0.04, abs=0.003)
    assert flipped.sum() / changed.sum() == pytest.approx(1 / 21, abs=0.01)
    added = (m - w)[changed & ~flipped]
    assert added.std() == pytest.approx(1.0, abs=0.05)  # N(0, 1) steps


def test_label_mutation_rate() -> None:
    rng = np.random.default_rng(0)
    labels = np.zeros((5000, 12), dtype=np.int64)
    m = mutate_labels(labels, 0.02, 16, rng)
    # A mutated label is a fresh uniform unit: it stays 0 with probability 1/16.
    assert (m != 0).mean() == pytest.approx(0.02 * 15 / 16, abs=0.002)
    assert set(np.unique(m)) == set(range(16))


def test_repoint_rate() -> None:
    rng = np.random.default_rng(0)
    bp = np.zeros((20000, 16), dtype=np.int64)
    assert (repoint(bp, 0.002, 1600, rng) != 0).mean() == pytest.approx(0.002, abs=0.0003)


@pytest.fixture
def small() -> HierarchicalSANE:
    return HierarchicalSANE(SANEParams(n_neurons=100, n_blueprints=20, n_hidden=8, n_genes=6))


def test_population_sizes_kept_and_elitism(small) -> None:
    rng = np.random.default_rng(3)
    state = small.init(rng)
    assert state.neuron_labels.shape == (100, 6) and state.blueprints.shape == (20, 8)
    assert all(len(set(row)) == 8 for row in state.blueprints)  # distinct at first
    for g in range(5):
        f = rng.random(20)
        new = small.tell(state, f, rng)
        assert new.generation == g + 1
        assert new.neuron_labels.shape == (100, 6) and new.blueprints.shape == (20, 8)
        assert new.blueprints.min() >= 0 and new.blueprints.max() < 100
        assert new.neuron_labels.min() >= 0 and new.neuron_labels.max() < 16
        top = ranking(f)[:4]  # the top 20% of blueprints are unchanged
        np.testing.assert_array_equal(new.blueprints[top], state.blueprints[top])
        nf = new.neuron_fitness
        top_neurons = ranking(nf)[:20]  # the top 20% of neurons are unchanged
        np.testing.assert_array_equal(
            new.neuron_weights[top_neurons], state.neuron_weights[top_neurons]
        )
        np.testing.assert_array_equal(
            new.neuron_labels[top_neurons], state.neuron_labels[top_neurons]
        )
        worst = ranking(nf)[60:]  # the worst 40% were replaced by children
        assert not np.array_equal(new.neuron_weights[worst], state.neuron_weights[worst])
        state = new


def test_children_are_made_of_parent_genes(small) -> None:
    rng = np.random.default_rng(5)
    p = SANEParams(
        n_neurons=100,
        n_blueprints=20,
        n_hidden=8,
        n_genes=6,
        weight_mutation_rate=0.0,
        label_mutation_rate=0.0,
        blueprint_mutation_rate=0.0,
    )
    sane = HierarchicalSANE(p)
    state = sane.init(rng)
    new = sane.tell(state, rng.random(20), rng)
    order = ranking(new.neuron_fitness)
    parent_genes = {
        (int(label), float(weight))
        for i in order[:20]
        for label, weight in zip(state.neuron_labels[i], state.neuron_weights[i], strict=True)
    }
    for slot in order[60:]:
        for label, weight in zip(new.neuron_labels[slot], new.neuron_weights[slot], strict=True):
            assert (int(label), float(weight)) in parent_genes


def test_pointers_redirected_to_offspring() -> None:
    p = SANEParams(
        n_neurons=100,
        n_blueprints=20,
        n_hidden=8,
        n_genes=6,
        redirect_rate=1.0,
        blueprint_mutation_rate=0.0,
    )
    sane = HierarchicalSANE(p)
    rng = np.random.default_rng(9)
    state = sane.init(rng)
    f = rng.random(20)
    new = sane.tell(state, f, rng)
    order_n = ranking(new.neuron_fitness)
    parents = set(order_n[:20].tolist())
    children = set(order_n[60:].tolist())
    child_rows = ranking(f)[12:]
    # With redirect_rate = 1, no blueprint child points at a neuron that bred, except through
    # the one random pointer each child gets.
    for row in child_rows:
        to_parents = [x for x in new.blueprints[row] if x in parents]
        assert len(to_parents) <= 1
    pointing_to_children = sum(x in children for row in child_rows for x in new.blueprints[row])
    assert pointing_to_children > len(child_rows)  # redirected pointers point at offspring


def test_same_seed_same_population_golden(small) -> None:
    def evolve(seed: int) -> SANEState:
        fit_rng = np.random.default_rng(100 + seed)
        return small.run(lambda nets, g: fit_rng.random(len(nets)), generations=4, seed=seed)

    a, b, c = evolve(1), evolve(1), evolve(2)
    assert a.equals(b) and not a.equals(c)
    # Golden values of the default-size population (design §6): a fixed seed, a fixed population.
    sane = HierarchicalSANE()
    state = sane.init(np.random.default_rng([0, 0, 0]))
    state = sane.tell(state, np.linspace(0, 1, 200), np.random.default_rng([0, 0, 1]))
    assert state.neuron_labels.shape == (1600, 12) and state.blueprints.shape == (200, 16)
    assert int(state.neuron_labels.sum()) == GOLDEN_LABEL_SUM
    assert int(state.blueprints.sum()) == GOLDEN_POINTER_SUM
    assert float(state.neuron_weights.sum()) == pytest.approx(GOLDEN_WEIGHT_SUM, abs=1e-9)


GOLDEN_LABEL_SUM = 142947
GOLDEN_POINTER_SUM = 2569384
GOLDEN_WEIGHT_SUM = 552.7396428713116


def test_nan_fitness_is_a_failure(small) -> None:
    rng = np.random.default_rng(2)
    state = small.init(rng)
    f = rng.random(20)
    f[3] = np.nan
    new = small.tell(state, f, rng)
    assert ranking(f)[-1] == 3
    assert np.all(np.isfinite(new.neuron_weights))
    with pytest.raises(InvalidArgument, match="finite or NaN"):
        small.tell(state, np.full(20, np.inf), rng)
    with pytest.raises(InvalidArgument, match=r"shape \(20,\)"):
        small.tell(state, np.zeros(19), rng)


def test_state_serialisation_round_trip(small, tmp_path) -> None:
    rng = np.random.default_rng(4)
    state = small.tell(small.init(rng), rng.random(20), rng)
    np.savez(tmp_path / "s.npz", **state.to_arrays())
    with np.load(tmp_path / "s.npz", allow_pickle=False) as data:
        back = SANEState.from_arrays(data)
    assert back.equals(state)
    with pytest.raises(ValueError):
        state.neuron_weights[0, 0] = 1.0  # states are replaced, never mutated


def test_ask_gives_one_genome_per_blueprint(small) -> None:
    state = small.init(np.random.default_rng(0))
    genomes = small.ask(state)
    assert len(genomes) == 20 and genomes.labels.shape == (20, 8, 6)
    assert not hasattr(genomes, "w_in")  # SANE knows labels, not what they connect
    i = 7
    np.testing.assert_array_equal(genomes.labels[i], state.neuron_labels[state.blueprints[i]])
    np.testing.assert_array_equal(genomes.weights[i], state.neuron_weights[state.blueprints[i]])
    w_in, w_out = decode_neurons(genomes.labels, genomes.weights)
    assert w_in.shape == (20, 8, 9) and w_out.shape == (20, 7, 8)


def test_params_validation() -> None:
    with pytest.raises(InvalidArgument, match="n_neurons"):
        SANEParams(n_neurons=0)
    with pytest.raises(InvalidArgument, match="top_fraction"):
        SANEParams(top_fraction=1.5)
    with pytest.raises(InvalidArgument, match="breeders make at most"):
        SANEParams(top_fraction=0.1, replace_fraction=0.5)


def test_unused_neurons_rank_below_used_ones_with_negative_scores() -> None:
    blueprints = np.array([[0, 1], [2, 3]])
    f = np.array([-0.5, -2.0])  # both networks moved the hand away
    nf = neuron_fitness(blueprints, f, n_neurons=6, top_k=5)
    np.testing.assert_allclose(nf, [-0.5, -0.5, -2.0, -2.0, -2.0, -2.0])
    order = ranking(nf)
    assert order[:2].tolist() == [0, 1]  # the better network's neurons breed first
    assert set(order[-4:].tolist()) == {2, 3, 4, 5}


def test_sane_improves_a_deterministic_problem() -> None:
    """Behaviour: on a fixed regression problem the best and median fitness improve."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-10, 10, (32, 9))
    y = np.tanh(x[:, :7] / 5)

    def fitness(genomes, generation):
        w_in, w_out = decode_neurons(genomes.labels, genomes.weights)
        out = forward(w_in[:, None], w_out[:, None], x[None])
        return -np.mean((out - y) ** 2, axis=(1, 2))

    seen = []
    sane = HierarchicalSANE()
    sane.run(fitness, 30, seed=0, callbacks=[lambda g: seen.append(g.fitness)])
    assert np.max(seen[-1]) > np.max(seen[0]) + 1.0
    assert np.median(seen[-1]) > np.median(seen[0]) + 5.0


def test_offspring_mutation_keeps_every_parent_intact() -> None:
    """``neuron_mutation="offspring"`` mutates only the children: every neuron that is not a
    replaced slot keeps its genes, so the networks of the kept top blueprints stay intact."""
    p = SANEParams(
        n_neurons=100, n_blueprints=20, n_hidden=8, n_genes=6, neuron_mutation="offspring"
    )
    sane = HierarchicalSANE(p)
    rng = np.random.default_rng(11)
    state = sane.init(rng)
    for _ in range(4):
        f = rng.random(20)
        new = sane.tell(state, f, rng)
        nf = new.neuron_fitness
        kept = ranking(nf)[: 100 - p.n_replace(100)]  # everything but the replaced worst 40%
        np.testing.assert_array_equal(new.neuron_weights[kept], state.neuron_weights[kept])
        np.testing.assert_array_equal(new.neuron_labels[kept], state.neuron_labels[kept])
        top = ranking(f)[:4]
        old_nets, new_nets = sane.ask(state), sane.ask(new)
        np.testing.assert_array_equal(new_nets.labels[top], old_nets.labels[top])
        np.testing.assert_array_equal(new_nets.weights[top], old_nets.weights[top])
        state = new
    # The paper's rule mutates below the breeders in place: some kept neuron changes.
    paper = HierarchicalSANE(SANEParams(n_neurons=100, n_blueprints=20, n_hidden=8, n_genes=6))
    s0 = paper.init(np.random.default_rng(11))
    s1 = paper.tell(s0, np.random.default_rng(1).random(20), np.random.default_rng(2))
    kept = ranking(s1.neuron_fitness)[20:60]
    assert not np.array_equal(s1.neuron_weights[kept], s0.neuron_weights[kept])
    with pytest.raises(OscarError, match="neuron mutation rule"):
        SANEParams(neuron_mutation="all")


def test_decoding_of_other_widths() -> None:
    labels = np.array([[0, 4, 5, 6], [1, 2, 3, 6]])
    weights = np.array([[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]])
    w_in, w_out = decode_neurons(labels, weights, n_inputs=4, n_outputs=3)
    np.testing.assert_array_equal(w_in, [[1, 0, 0, 0], [0, 5, 6, 7]])
    np.testing.assert_array_equal(w_out, [[2, 0], [3, 0], [4, 8]])
    sane = HierarchicalSANE(SANEParams(n_neurons=40, n_blueprints=10, n_units=7))
    batch = sane.ask(sane.init(np.random.default_rng(0)))
    assert batch.labels.max() <= 6
    w_in, w_out = decode_neurons(batch.labels, batch.weights, n_inputs=4, n_outputs=3)
    assert w_in.shape == (10, 16, 4) and w_out.shape == (10, 3, 16)
    with pytest.raises(InvalidArgument, match="gene labels must be in 0..5"):
        decode_neurons(batch.labels, batch.weights, n_inputs=4, n_outputs=2)
