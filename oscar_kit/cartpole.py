"""A check of our SANE on SANE's own benchmark: balancing a pole on a cart.

Moriarty, D. E. & Miikkulainen, R. (1996). "Efficient reinforcement learning through symbiotic
evolution." Machine Learning 22:11-32 (the SANE paper) report that on the inverted pendulum SANE
"formed effective networks 9 to 16 times faster than the Adaptive Heuristic Critic and 2 times
faster than Q-learning and the GENITOR neuro-evolution approach without loss of generalization"
(abstract). This module re-creates that task and runs :class:`oscar_kit.sane.HierarchicalSANE`
(the algorithm used for the arm, unchanged) with SANE's population sizes for this task, and
counts balance attempts: one attempt is one trial of one network, from a start state until the
pole falls, the cart leaves the track, or the network has balanced the pole for
:data:`SUCCESS_STEPS` time steps. Only the paper's first page could be read; the rest of the
protocol comes from the classic task and secondary sources.

The protocol, its sources and what had to be chosen are in ``docs/sane_cartpole.md``. In short:

* Cart-pole: the Barto, Sutton & Anderson (1983) equations without friction, Euler steps of
  :data:`TAU` = 0.02 s, a bang-bang force of ±10 N, failure when ``|x| > 2.4`` m or
  ``|theta| > 12°`` (the same system as gymnasium's ``CartPole-v1``; the tests check this).
* Network: 5 inputs (the four state variables scaled to [0, 1] over :data:`INPUT_RANGES`, and a
  constant 0.5 bias input), 8 sigmoid hidden units, 2 output units; the cart is pushed right
  when output 1 is larger than output 0, else left. The output units are sigmoid in SANE;
  as the sigmoid is strictly increasing, comparing the two outputs' net inputs makes the same
  choice, without ties from the sigmoid saturating to 1.0 in floating point.
* SANE: 200 neurons of 5 connections, 8 hidden units per network, 200 networks per generation
  (:func:`paper_params`). Our SANE is the *hierarchical* version (a blueprint population picks
  each network's neurons); the 1996 paper's SANE picks the neurons at random. The blueprint
  population has 200 members so that a generation still evaluates 200 networks; with
  ``formation="random"`` the blueprints are redrawn at random every generation instead (the
  1996 network formation, used by ``docs/experiments/sane_cartpole.py`` to measure what the
  hierarchy changes).

Everything random comes from a seed: generation ``g`` breeds with ``default_rng([seed, g, 1])``
(as :meth:`HierarchicalSANE.run`), the first population comes from ``default_rng([seed, 0, 0])``,
the start states of generation ``g`` from ``default_rng([seed, g, 2])`` and, with
``formation="random"``, its networks from ``default_rng([seed, g, 3])``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument
from oscar_kit.network import decode_neurons, sigmoid
from oscar_kit.sane import GenomeBatch, HierarchicalSANE, SANEParams, SANEState

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# ---------------------------------------------------------------- cart-pole (Barto et al. 1983)
GRAVITY = 9.8
"""Gravitational acceleration [m/s²]."""
MASS_CART = 1.0
"""Mass of the cart [kg]."""
MASS_POLE = 0.1
"""Mass of the pole [kg]."""
HALF_LENGTH = 0.5
"""Half the pole's length (pivot to centre of mass) [m]."""
FORCE = 10.0
"""Magnitude of the push on the cart [N]."""
TAU = 0.02
"""Time step of the Euler integration [s]."""
X_LIMIT = 2.4
"""The cart fails beyond ``±X_LIMIT`` [m] from the track centre."""
THETA_LIMIT = math.radians(12.0)
"""The pole fails beyond ``±THETA_LIMIT`` [rad] from upright."""
SUCCESS_STEPS = 120_000
"""Time steps a network must balance for the task to count as learned (40 simulated minutes)."""

# ---------------------------------------------------------------- the controller network
N_INPUTS = 5
"""Network inputs: the four scaled state variables and a bias input."""
N_OUTPUTS = 2
"""Network outputs: push left (0) and push right (1)."""
BIAS_INPUT = 0.5
"""Activation of the bias input."""
INPUT_RANGES: tuple[tuple[float, float], ...] = (
    (-X_LIMIT, X_LIMIT),
    (-1.5, 1.5),
    (-THETA_LIMIT, THETA_LIMIT),
    (-math.radians(60.0), math.radians(60.0)),
)
"""Per state variable (x [m], x_dot [m/s], theta [rad], theta_dot [rad/s]) the range mapped onto
[0, 1] for the network; also the box random start states are drawn from."""

# ---------------------------------------------------------------- SANE sizes of the 1996 paper
N_NEURONS = 200
"""Neuron population."""
N_HIDDEN = 8
"""Hidden units (neurons) per network."""
N_CONNECTIONS = 5
"""Connections (label, weight genes) per neuron."""
NETWORKS_PER_GENERATION = 200
"""Networks evaluated per generation (our blueprint population)."""

GENERALIZATION_FRACTIONS = (0.05, 0.25, 0.5, 0.75, 0.95)
"""Generalization test: each state variable at these fractions of its :data:`INPUT_RANGES`
range, all 5⁴ = 625 combinations."""
GENERALIZATION_STEPS = 1000
"""Generalization test: a start state counts as balanced after this many steps."""

STARTS = ("random", "center")
FORMATIONS = ("hierarchical", "random")

_TOTAL_MASS = MASS_CART + MASS_POLE
_POLEMASS_LENGTH = MASS_POLE * HALF_LENGTH
_LOW = np.array([r[0] for r in INPUT_RANGES])
_SPAN = np.array([r[1] - r[0] for r in INPUT_RANGES])


# ================================================================ dynamics
def _step_columns(
    x: FloatArray, x_dot: FloatArray, theta: FloatArray, theta_dot: FloatArray, push: BoolArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    force = np.where(push, FORCE, -FORCE)
    cos = np.cos(theta)
    sin = np.sin(theta)
    temp = (force + _POLEMASS_LENGTH * np.square(theta_dot) * sin) / _TOTAL_MASS
    theta_acc = (GRAVITY * sin - cos * temp) / (
        HALF_LENGTH * (4.0 / 3.0 - MASS_POLE * np.square(cos) / _TOTAL_MASS)
    )
    x_acc = temp - _POLEMASS_LENGTH * theta_acc * cos / _TOTAL_MASS
    return (
        x + TAU * x_dot,
        x_dot + TAU * x_acc,
        theta + TAU * theta_dot,
        theta_dot + TAU * theta_acc,
    )


def _check_states(state: npt.ArrayLike, name: str = "state") -> FloatArray:
    s = np.asarray(state, dtype=np.float64)
    if s.ndim < 1 or s.shape[-1] != 4:
        raise InvalidArgument(
            f"{name} must have last dimension 4 (x, x_dot, theta, theta_dot), got shape {s.shape}"
        )
    if not np.all(np.isfinite(s)):
        raise InvalidArgument(f"{name} must be finite")
    return s


def step(state: npt.ArrayLike, push_right: npt.ArrayLike) -> FloatArray:
    """One Euler step of the cart-pole.

    Args:
        state: ``(x, x_dot, theta, theta_dot)`` [m, m/s, rad, rad/s], shape (..., 4); theta is
            0 upright and positive clockwise (the pole leaning towards +x).
        push_right: Whether the cart is pushed towards +x (else towards -x), broadcastable to
            ``state.shape[:-1]``.

    Returns:
        The next state, shape (..., 4).

    Raises:
        InvalidArgument: ``state`` is not (..., 4) or not finite, or ``push_right`` does not
            broadcast.
    """
    s = _check_states(state)
    push = np.asarray(push_right, dtype=bool)
    try:
        push = np.broadcast_to(push, s.shape[:-1])
    except ValueError as exc:
        raise InvalidArgument(
            f"push_right of shape {push.shape} does not broadcast to {s.shape[:-1]}"
        ) from exc
    return np.stack(_step_columns(s[..., 0], s[..., 1], s[..., 2], s[..., 3], push), axis=-1)


def failed(state: npt.ArrayLike) -> BoolArray:
    """Whether the cart is off the track or the pole has fallen, shape ``state.shape[:-1]``."""
    s = _check_states(state)
    return np.asarray((np.abs(s[..., 0]) > X_LIMIT) | (np.abs(s[..., 2]) > THETA_LIMIT))


def network_inputs(state: npt.ArrayLike) -> FloatArray:
    """The network's 5 inputs: each state variable scaled to [0, 1] over its
    :data:`INPUT_RANGES` range (not clipped), then the bias input; shape (..., 5)."""
    s = _check_states(state)
    scaled = (s - _LOW) / _SPAN
    bias = np.full((*s.shape[:-1], 1), BIAS_INPUT)
    return np.concatenate([scaled, bias], axis=-1)


def _check_networks(w_in: npt.ArrayLike, w_out: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    a = np.asarray(w_in, dtype=np.float64)
    b = np.asarray(w_out, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != N_INPUTS:
        raise InvalidArgument(f"w_in must have shape (networks, hidden, {N_INPUTS}), got {a.shape}")
    if b.shape != (a.shape[0], N_OUTPUTS, a.shape[1]):
        raise InvalidArgument(
            f"w_out must have shape ({a.shape[0]}, {N_OUTPUTS}, {a.shape[1]}) to match w_in "
            f"{a.shape}, got {b.shape}"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InvalidArgument("network weights must be finite")
    return a, b


def _push_right(w_in: FloatArray, w_out: FloatArray, inputs: FloatArray) -> BoolArray:
    hidden = sigmoid(np.matmul(w_in, inputs[..., None]))
    net = np.matmul(w_out, hidden)[..., 0]
    return np.asarray(net[..., 1] > net[..., 0])


def push_right(w_in: npt.ArrayLike, w_out: npt.ArrayLike, state: npt.ArrayLike) -> BoolArray:
    """Each network's choice for its state: ``True`` = push right (output 1 > output 0).

    Args:
        w_in: Input-to-hidden weights, shape (networks, hidden, 5).
        w_out: Hidden-to-output weights, shape (networks, 2, hidden).
        state: One state per network, shape (networks, 4).

    Raises:
        InvalidArgument: Shapes that do not match, or non-finite values.
    """
    a, b = _check_networks(w_in, w_out)
    s = _check_states(state)
    if s.shape != (a.shape[0], 4):
        raise InvalidArgument(f"state must have shape ({a.shape[0]}, 4), got {s.shape}")
    return _push_right(a, b, network_inputs(s))


def _check_count(name: str, value: object, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidArgument(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise InvalidArgument(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def balance(
    w_in: npt.ArrayLike,
    w_out: npt.ArrayLike,
    starts: npt.ArrayLike,
    max_steps: int = SUCCESS_STEPS,
) -> IntArray:
    """Run one balance attempt per network, all at once.

    Each network controls its own cart-pole from its start state; at every time step it sees
    the state, chooses a push, and the system takes one :func:`step`. The attempt ends when the
    new state has :func:`failed` or after ``max_steps`` steps. A network's result does not
    depend on the other networks in the batch.

    Args:
        w_in: Input-to-hidden weights, shape (networks, hidden, 5).
        w_out: Hidden-to-output weights, shape (networks, 2, hidden).
        starts: Start states, shape (networks, 4).
        max_steps: Steps after which an attempt counts as balanced.

    Returns:
        Per network the number of steps it kept the system within the limits (``max_steps``
        for a network that balanced the pole), shape (networks,).

    Raises:
        InvalidArgument: Shapes that do not match, non-finite values, or ``max_steps < 1``.
    """
    a, b = _check_networks(w_in, w_out)
    s = _check_states(starts, "starts")
    if s.shape != (a.shape[0], 4):
        raise InvalidArgument(f"starts must have shape ({a.shape[0]}, 4), got {s.shape}")
    limit = _check_count("max_steps", max_steps)
    steps = np.full(a.shape[0], limit, dtype=np.int64)
    alive = np.arange(a.shape[0])
    x, x_dot, theta, theta_dot = (np.array(s[:, i]) for i in range(4))
    for t in range(limit):
        if alive.size == 0:
            break
        inputs = np.stack(
            [
                (x - _LOW[0]) / _SPAN[0],
                (x_dot - _LOW[1]) / _SPAN[1],
                (theta - _LOW[2]) / _SPAN[2],
                (theta_dot - _LOW[3]) / _SPAN[3],
                np.full(alive.size, BIAS_INPUT),
            ],
            axis=1,
        )
        push = _push_right(a, b, inputs)
        x, x_dot, theta, theta_dot = _step_columns(x, x_dot, theta, theta_dot, push)
        down = (np.abs(x) > X_LIMIT) | (np.abs(theta) > THETA_LIMIT)
        if down.any():
            steps[alive[down]] = t
            keep = ~down
            alive, a, b = alive[keep], a[keep], b[keep]
            x, x_dot, theta, theta_dot = x[keep], x_dot[keep], theta[keep], theta_dot[keep]
    return steps


def random_starts(rng: np.random.Generator, n: int) -> FloatArray:
    """``n`` start states, each variable uniform over its :data:`INPUT_RANGES` range."""
    count = _check_count("n", n, 0)
    return rng.uniform(_LOW, _LOW + _SPAN, size=(count, 4))


def generalization_starts() -> FloatArray:
    """The 625 start states of the generalization test, shape (625, 4)."""
    f = np.array(GENERALIZATION_FRACTIONS)
    grid = np.stack(np.meshgrid(f, f, f, f, indexing="ij"), axis=-1).reshape(-1, 4)
    return _LOW + grid * _SPAN


def generalization(
    w_in: npt.ArrayLike, w_out: npt.ArrayLike, steps: int = GENERALIZATION_STEPS
) -> int:
    """How many of the 625 :func:`generalization_starts` one network balances for ``steps``.

    Args:
        w_in: The network's input-to-hidden weights, shape (hidden, 5).
        w_out: Its hidden-to-output weights, shape (2, hidden).
        steps: Steps a start must be balanced for.

    Raises:
        InvalidArgument: Wrong shapes, non-finite weights, or ``steps < 1``.
    """
    a = np.asarray(w_in, dtype=np.float64)
    b = np.asarray(w_out, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2:
        raise InvalidArgument(
            f"w_in and w_out must be one network's matrices (hidden, {N_INPUTS}) and "
            f"({N_OUTPUTS}, hidden), got {a.shape} and {b.shape}"
        )
    starts = generalization_starts()
    n = len(starts)
    done = balance(np.repeat(a[None], n, 0), np.repeat(b[None], n, 0), starts, steps)
    return int(np.count_nonzero(done >= steps))


# ================================================================ SANE on the task
def paper_params(**overrides: object) -> SANEParams:
    """:class:`SANEParams` with the 1996 paper's sizes for this task.

    200 neurons of 5 connections, 8 hidden units per network, 200 networks (blueprints) per
    generation, 5 + 2 = 7 labels; every rate is our SANE's default. ``overrides`` replace any
    field (e.g. ``neuron_fitness_top_k=200``).

    Raises:
        InvalidArgument: An unknown field, or values :class:`SANEParams` rejects.
    """
    fields = {f.name for f in dataclasses.fields(SANEParams)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise InvalidArgument(f"unknown SANEParams fields {unknown}; valid: {sorted(fields)}")
    if "n_units" in overrides and overrides["n_units"] != N_INPUTS + N_OUTPUTS:
        raise InvalidArgument(f"n_units must be {N_INPUTS + N_OUTPUTS} for the cart-pole network")
    values: dict[str, object] = {
        "n_neurons": N_NEURONS,
        "n_blueprints": NETWORKS_PER_GENERATION,
        "n_hidden": N_HIDDEN,
        "n_genes": N_CONNECTIONS,
        "n_units": N_INPUTS + N_OUTPUTS,
    }
    values.update(overrides)
    return SANEParams(**values)  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class CartPoleResult:
    """The outcome of one SANE run on the cart-pole (:func:`evolve_balancer`).

    Attributes:
        seed: The run's seed.
        success: Whether a network balanced the pole for ``success_steps`` steps.
        attempts: Balance attempts used: every network evaluated before the first that
            balanced, plus that one (all attempts made, if none did).
        generations: Generations evaluated (including the one that succeeded).
        best_steps: The longest any network balanced.
        start: ``"random"`` or ``"center"`` start states.
        formation: ``"hierarchical"`` (blueprints) or ``"random"`` network formation.
        success_steps: The success criterion used.
        w_in: Input-to-hidden weights of the network that balanced (else of the best network),
            shape (hidden, 5).
        w_out: Its hidden-to-output weights, shape (2, hidden).
    """

    seed: int
    success: bool
    attempts: int
    generations: int
    best_steps: int
    start: str
    formation: str
    success_steps: int
    w_in: FloatArray
    w_out: FloatArray


def _random_blueprints(params: SANEParams, rng: np.random.Generator) -> IntArray:
    rows = [
        rng.choice(params.n_neurons, size=params.n_hidden, replace=False)
        for _ in range(params.n_blueprints)
    ]
    return np.stack(rows).astype(np.int64)


def evolve_balancer(
    seed: int,
    *,
    max_attempts: int = 100_000,
    start: str = "random",
    formation: str = "hierarchical",
    params: SANEParams | None = None,
    success_steps: int = SUCCESS_STEPS,
) -> CartPoleResult:
    """Evolve a pole balancer with :class:`HierarchicalSANE` until one network succeeds.

    Each generation evaluates every network of :meth:`HierarchicalSANE.ask` once (one attempt
    each, fitness = steps balanced), in ``ask`` order; the run stops at the first network that
    balances for ``success_steps`` steps, and the attempts are counted up to and including it,
    as if the networks had been tried one after another. Otherwise
    :meth:`HierarchicalSANE.tell` breeds the next generation.

    Args:
        seed: Seed of the run (non-negative); see the module docstring for the streams.
        max_attempts: Give up (``success=False``) once this many attempts are used; the
            generation that crosses it is still evaluated in full.
        start: ``"random"``: each attempt starts from its own state, uniform over
            :data:`INPUT_RANGES`; ``"center"``: every attempt starts at rest, centred and
            upright.
        formation: ``"hierarchical"``: networks are our SANE's blueprints;
            ``"random"``: every generation's blueprints are redrawn, each network
            ``n_hidden`` distinct neurons picked at random (the 1996 paper's formation), so
            only the neuron level evolves.
        params: SANE sizes and rates (default :func:`paper_params`); must have 7 labels.
        success_steps: Steps that count as balanced.

    Returns:
        A :class:`CartPoleResult`.

    Raises:
        InvalidArgument: A bad seed, count, choice or ``params``.
    """
    run_seed = _check_count("seed", seed, 0)
    budget = _check_count("max_attempts", max_attempts)
    limit = _check_count("success_steps", success_steps)
    if start not in STARTS:
        raise InvalidArgument(f"start must be one of {STARTS}, got {start!r}")
    if formation not in FORMATIONS:
        raise InvalidArgument(f"formation must be one of {FORMATIONS}, got {formation!r}")
    p = paper_params() if params is None else params
    if not isinstance(p, SANEParams):
        raise InvalidArgument(f"params must be a SANEParams, got {type(p).__name__}")
    if p.n_units != N_INPUTS + N_OUTPUTS:
        raise InvalidArgument(
            f"params.n_units must be {N_INPUTS + N_OUTPUTS} ({N_INPUTS} inputs, {N_OUTPUTS} "
            f"outputs), got {p.n_units}"
        )
    sane = HierarchicalSANE(p)
    state: SANEState = sane.init(np.random.default_rng([run_seed, 0, 0]))
    attempts = 0
    best = (-1, np.zeros((p.n_hidden, N_INPUTS)), np.zeros((N_OUTPUTS, p.n_hidden)))
    while True:
        g = state.generation
        if formation == "random":
            blueprints = _random_blueprints(p, np.random.default_rng([run_seed, g, 3]))
            state = dataclasses.replace(state, blueprints=blueprints)
        genomes: GenomeBatch = sane.ask(state)
        w_in, w_out = decode_neurons(genomes.labels, genomes.weights, N_INPUTS, N_OUTPUTS)
        n = len(genomes)
        if start == "random":
            starts = random_starts(np.random.default_rng([run_seed, g, 2]), n)
        else:
            starts = np.zeros((n, 4))
        steps = balance(w_in, w_out, starts, limit)
        top = int(np.argmax(steps))
        if steps[top] > best[0]:
            best = (int(steps[top]), w_in[top].copy(), w_out[top].copy())
        won = np.flatnonzero(steps >= limit)
        if won.size:
            first = int(won[0])
            return _result(
                run_seed,
                True,
                attempts + first + 1,
                g + 1,
                best,
                start,
                formation,
                limit,
                w_in[first],
                w_out[first],
            )
        attempts += n
        if attempts >= budget:
            return _result(
                run_seed, False, attempts, g + 1, best, start, formation, limit, best[1], best[2]
            )
        state = sane.tell(state, steps.astype(np.float64), np.random.default_rng([run_seed, g, 1]))


def _result(
    seed: int,
    success: bool,
    attempts: int,
    generations: int,
    best: tuple[int, FloatArray, FloatArray],
    start: str,
    formation: str,
    limit: int,
    w_in: FloatArray,
    w_out: FloatArray,
) -> CartPoleResult:
    a, b = np.array(w_in), np.array(w_out)
    a.setflags(write=False)
    b.setflags(write=False)
    return CartPoleResult(
        seed, success, attempts, generations, best[0], start, formation, limit, a, b
    )


__all__ = [
    "FORCE",
    "GENERALIZATION_FRACTIONS",
    "GENERALIZATION_STEPS",
    "INPUT_RANGES",
    "NETWORKS_PER_GENERATION",
    "N_CONNECTIONS",
    "N_HIDDEN",
    "N_INPUTS",
    "N_NEURONS",
    "N_OUTPUTS",
    "SUCCESS_STEPS",
    "TAU",
    "THETA_LIMIT",
    "X_LIMIT",
    "CartPoleResult",
    "balance",
    "evolve_balancer",
    "failed",
    "generalization",
    "generalization_starts",
    "network_inputs",
    "paper_params",
    "push_right",
    "random_starts",
    "step",
]
