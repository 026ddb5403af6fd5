"""The 9-16-7 controller network of Moriarty & Miikkulainen (1996, §4.2; design §4).

Inputs (9): target − hand [cm] capped to ±10, then the six proximity sensors [cm]. Hidden (16):
sigmoid units. Outputs (7), in order ``[dir1, mag1, dir2, mag2, dir3, mag3, override]``: per
controlled joint a linear *direction* unit (its sign) and a sigmoid *magnitude* unit scaled to
the stage's step limit, and a linear *override* unit that stops the arm when positive.

As in SANE, each hidden neuron is a list of (label, weight) genes; a label in ``0..8`` is a
connection from that input to the neuron, a label in ``9..15`` a connection from the neuron to
output ``label - 9``. Repeated labels add up. There are no biases and no other connections.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.controller import (
    N_INPUTS,
    PRIMARY_STEP_DEG,
    SECONDARY_STEP_DEG,
    Action,
    Observation,
    decode_action,
)
from oscar_kit.errors import FileFormatError, InvalidArgument
from oscar_kit.reach.rules import (
    MAX_MOVES,
    JointLimitRule,
    ReachRules,
    check_full_step_at,
    check_joint_limits,
)
from oscar_kit.world.layout import SensorLayout, get_layout

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

N_HIDDEN = 16
N_OUTPUTS = 7
N_UNITS = N_INPUTS + N_OUTPUTS
STAGES = {"primary": PRIMARY_STEP_DEG, "secondary": SECONDARY_STEP_DEG}
FORMAT = "oscar_kit.ControllerNetwork"
FORMAT_VERSION = 1


def sigmoid(x: FloatArray) -> FloatArray:
    """The logistic function, overflow-safe."""
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def decode_neurons(
    labels: IntArray,
    weights: FloatArray,
    n_inputs: int = N_INPUTS,
    n_outputs: int = N_OUTPUTS,
) -> tuple[FloatArray, FloatArray]:
    """Weight matrices of the networks defined by hidden neurons.

    A label in ``0..n_inputs-1`` connects that input to the neuron, a label in
    ``n_inputs..n_inputs+n_outputs-1`` connects the neuron to output ``label - n_inputs``;
    repeated labels add up, in gene order (SANE's encoding). The defaults are the 9-16-7
    controller's.

    Args:
        labels: Gene labels, shape (..., hidden, genes).
        weights: Gene weights, same shape.
        n_inputs: Number of input units.
        n_outputs: Number of output units.

    Returns:
        ``w_in`` of shape (..., hidden, n_inputs) and ``w_out`` of shape (..., n_outputs, hidden).
    """
    labels = np.asarray(labels)
    weights = np.asarray(weights, dtype=np.float64)
    if labels.shape != weights.shape or labels.ndim < 2:
        raise InvalidArgument(
            f"labels and weights must have the same shape (..., hidden, genes); "
            f"got {labels.shape} and {weights.shape}"
        )
    n_units = n_inputs + n_outputs
    if labels.size and (labels.min() < 0 or labels.max() >= n_units):
        raise InvalidArgument(f"gene labels must be in 0..{n_units - 1}")
    # Each neuron's genes added into its units, in gene order (a scatter-add).
    lead, genes = labels.shape[:-1], labels.shape[-1]
    rows = math.prod(lead)
    slots = np.arange(rows)[:, None] * n_units + labels.reshape(rows, genes)
    per_unit = np.bincount(slots.ravel(), weights.reshape(-1), minlength=rows * n_units).reshape(
        *lead, n_units
    )  # (..., hidden, units)
    w_in = per_unit[..., :n_inputs]
    w_out = np.swapaxes(per_unit[..., n_inputs:], -1, -2)
    return np.ascontiguousarray(w_in), np.ascontiguousarray(w_out)


def widen_labels(labels: IntArray, network: SensorLayout, layout: SensorLayout) -> IntArray:
    """SANE gene labels of networks reading ``network``, relabelled for ``layout``, a layout
    that :meth:`~oscar_kit.world.layout.SensorLayout.extends` it: the offsets' and the
    sensors' labels stay, every later one (further inputs, then the outputs) moves past the
    added sensors. The networks are the same; the added sensors have no connections.

    Raises:
        InvalidArgument: ``layout`` does not extend ``network``.
    """
    if not layout.extends(network):
        raise InvalidArgument(
            f"sensor layout {layout.name!r} does not extend {network.name!r} (its sites first, "
            "with the same range, reading and further inputs): a network of one cannot be "
            "relabelled for the other"
        )
    labels = np.asarray(labels, dtype=np.int64)
    shift = layout.n_inputs - network.n_inputs
    return np.where(labels >= network.sensor_columns.stop, labels + shift, labels)


def network_digest(net: ControllerNetwork) -> str:
    """A SHA-256 digest of a network's genes, stage and scales (what it computes), e.g. to
    tell whether the primary a secondary was evolved after is still the same."""
    import hashlib

    h = hashlib.sha256()
    h.update(net.labels.astype(np.int64).tobytes())
    h.update(net.weights.astype(np.float64).tobytes())
    h.update(f"{net.stage}:{net.input_scale!r}:{net.output_scale!r}".encode())
    full = net.full_step_at
    if full != 1.0:  # the paper's decoding leaves the digests of earlier networks as they were
        h.update(f":full_step_at={full!r}".encode())
    return h.hexdigest()


def check_scale(name: str, value: object) -> float:
    """A valid weight scale (a finite number > 0), as a float."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        raise InvalidArgument(f"{name} must be a number > 0, got {value!r}")
    scale = float(value)
    if not (math.isfinite(scale) and scale > 0.0):
        raise InvalidArgument(f"{name} must be a finite number > 0, got {value!r}")
    return scale


def forward(w_in: FloatArray, w_out: FloatArray, x: FloatArray) -> FloatArray:
    """Output activations (dir linear, mag sigmoid, override linear) for inputs ``x``.

    Shapes: ``w_in`` (..., 16, 9), ``w_out`` (..., 7, 16), ``x`` (..., 9) → (..., 7).
    """
    hidden = sigmoid(np.einsum("...hi,...i->...h", w_in, x))
    out = np.einsum("...oh,...h->...o", w_out, hidden)
    out[..., 1:6:2] = sigmoid(out[..., 1:6:2])
    return out


@dataclass(eq=False)
class ControllerNetwork:
    """A 9-16-7 controller network.

    Attributes:
        labels: Gene labels of the hidden neurons, shape (16, genes).
        weights: Gene weights, shape (16, genes).
        stage: ``"primary"`` (5° steps) or ``"secondary"`` (1° steps).
        metadata: Free-form provenance (seed, mode, command, version, ...), JSON-serialisable.
            ``metadata["joint_limits"]`` is the joint-limit rule the network was evolved
            under (:attr:`joint_limits`); ``metadata["sensors"]`` the sensor layout it reads
            (:attr:`layout`: a layout's dict or name; the paper's six hand sensors if absent),
            which sets its number of inputs (3 + the layout's sensors).
        input_scale: Every input is multiplied by this before the hidden layer (1.0: the
            paper's raw centimetres). The paper fixes the inputs, not the scale of the weights
            that read them; a scale of 0.1 puts the capped offsets in [-1, 1] and the free
            sensors at 1.0, where the sigmoid hidden units respond gradually instead of as
            steps. It is part of the network: saved, loaded and applied by every back-end
            (folded into :attr:`w_in`).
        output_scale: The hidden-to-output weights are multiplied by this (1.0: as evolved).
            Only the magnitude units feel it (a direction unit and the override act on their
            sign alone): it is the gain of the magnitude sigmoids, which the paper leaves
            open like the input scale. Below 1 the step sizes vary smoothly with the hidden
            activity instead of being all-or-nothing. Folded into :attr:`w_out`.
    """

    labels: IntArray
    weights: FloatArray
    stage: str = "primary"
    metadata: dict[str, Any] = field(default_factory=dict)
    input_scale: float = 1.0
    output_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.stage not in STAGES:
            raise InvalidArgument(f"stage must be one of {sorted(STAGES)}, got {self.stage!r}")
        self.labels = np.asarray(self.labels, dtype=np.int64)
        self.weights = np.asarray(self.weights, dtype=np.float64)
        if self.labels.ndim != 2 or self.labels.shape[0] != N_HIDDEN:
            raise InvalidArgument(
                f"a network needs {N_HIDDEN} hidden neurons, got {self.labels.shape}"
            )
        if not np.all(np.isfinite(self.weights)):
            raise InvalidArgument("network weights must be finite")
        self.input_scale = check_scale("input_scale", self.input_scale)
        self.output_scale = check_scale("output_scale", self.output_scale)
        self.layout: SensorLayout = get_layout(self.metadata.get("sensors"))
        w_in, w_out = decode_neurons(self.labels, self.weights, self.layout.n_inputs)
        self.w_in = w_in * self.input_scale if self.input_scale != 1.0 else w_in
        self.w_out = w_out * self.output_scale if self.output_scale != 1.0 else w_out

    @classmethod
    def from_matrices(
        cls,
        w_in: npt.ArrayLike,
        w_out: npt.ArrayLike,
        stage: str = "primary",
        metadata: dict[str, Any] | None = None,
    ) -> ControllerNetwork:
        """The network with the given weight matrices, as 16 genes per neuron.

        Each hidden neuron gets one gene per unit (labels ``0..15``) whose weight is the matrix
        entry, so :func:`decode_neurons` gives back exactly ``w_in`` and ``w_out``. Used by the
        rollout back-ends, whose networks arrive as matrices.

        Args:
            w_in: Input-to-hidden weights, shape (16, 9).
            w_out: Hidden-to-output weights, shape (7, 16).
            stage: ``"primary"`` or ``"secondary"``.
            metadata: Provenance, JSON-serialisable.

        Raises:
            InvalidArgument: Wrong shapes or non-finite weights.
        """
        a = np.asarray(w_in, dtype=np.float64)
        b = np.asarray(w_out, dtype=np.float64)
        meta = {} if metadata is None else dict(metadata)
        n_inputs = get_layout(meta.get("sensors")).n_inputs
        if a.shape != (N_HIDDEN, n_inputs) or b.shape != (N_OUTPUTS, N_HIDDEN):
            raise InvalidArgument(
                f"w_in must have shape ({N_HIDDEN}, {n_inputs}) (the inputs of the sensor layout "
                f"in metadata['sensors'], the paper's if absent) and w_out ({N_OUTPUTS}, "
                f"{N_HIDDEN}); got {a.shape} and {b.shape}"
            )
        n_units = n_inputs + N_OUTPUTS
        labels = np.broadcast_to(np.arange(n_units), (N_HIDDEN, n_units)).copy()
        weights = np.concatenate([a, b.T], axis=1)
        return cls(labels, weights, stage, meta)

    def dense(self) -> ControllerNetwork:
        """The same network with one gene per unit (labels ``0..inputs+6`` in order, each
        weight the sum of the genes of that label, 0 where SANE made no connection): it
        computes exactly what this one does, and a search over its weights may use every
        connection."""
        w_in, w_out = decode_neurons(self.labels, self.weights, self.n_inputs)
        d = ControllerNetwork.from_matrices(w_in, w_out, self.stage, self.metadata)
        return ControllerNetwork(
            d.labels, d.weights, self.stage, self.metadata, self.input_scale, self.output_scale
        )

    @property
    def step_limit_deg(self) -> float:
        """The stage's step limit [deg]."""
        return STAGES[self.stage]

    @property
    def joint_limits(self) -> JointLimitRule:
        """The joint-limit rule the network was evolved under, and is replayed under.

        Networks saved before the rule was recorded were all evolved under ``"end"``.
        """
        return check_joint_limits(str(self.metadata.get("joint_limits", "end")))

    @property
    def rules(self) -> ReachRules:
        """The trial rules the network was evolved under, and is replayed under.

        The stage's step limit, and from :attr:`metadata` the collision mode (``"hand"`` if
        not recorded), the moves per trial (40), :attr:`joint_limits`, :attr:`layout` and
        ``full_step_at`` (1.0, the paper's decoding, if not recorded).
        """
        return ReachRules(
            mode=str(self.metadata.get("mode", "hand")),  # type: ignore[arg-type]
            step_limit_deg=self.step_limit_deg,
            max_moves=int(self.metadata.get("max_moves", MAX_MOVES)),
            joint_limits=self.joint_limits,
            sensors=self.layout,
            full_step_at=self.full_step_at,
        )

    @property
    def full_step_at(self) -> float:
        """The magnitude activation that takes the full step (``metadata["full_step_at"]``;
        1.0, the paper's decoding, if not recorded; :class:`~oscar_kit.reach.rules.ReachRules`).
        """
        return check_full_step_at(self.metadata.get("full_step_at", 1.0))

    @property
    def n_inputs(self) -> int:
        """Number of inputs: 3 offset components, the layout's sensors and its joint angles if
        it reads them (9 for the paper)."""
        return self.layout.n_inputs

    @property
    def step_limit_rad(self) -> float:
        """The stage's step limit [rad]."""
        return math.radians(self.step_limit_deg)

    @property
    def name(self) -> str:
        """A short label for reports."""
        return str(self.metadata.get("name", f"sane-{self.stage}"))

    def outputs(self, x: npt.ArrayLike) -> FloatArray:
        """The 7 output activations for network inputs ``x`` (shape (k,) or (n, k), k =
        :attr:`n_inputs`)."""
        arr = np.asarray(x, dtype=np.float64)
        if arr.shape[-1:] != (self.n_inputs,):
            raise InvalidArgument(
                f"network inputs must have last dimension {self.n_inputs} (3 offsets, the "
                f"{self.layout.n_sensors} sensors of layout {self.layout.name!r}"
                f"{' and 3 joint angles' if self.layout.joint_inputs else ''}"
                f"{' and the constant' if self.layout.bias_input else ''}), got {arr.shape}"
            )
        return forward(self.w_in, self.w_out, arr)

    def act(self, observation: Observation) -> Action:
        """The network's move for an observation (reads only ``observation.vector``)."""
        return decode_action(
            self.outputs(observation.vector), self.step_limit_rad, self.full_step_at
        )

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Write the network as ``.npz`` (no pickles); returns the path written."""
        path = Path(path)
        meta = json.dumps(
            {
                "stage": self.stage,
                "metadata": self.metadata,
                "input_scale": self.input_scale,
                "output_scale": self.output_scale,
            },
            sort_keys=True,
        )
        from oscar_kit.files import temporary_path

        tmp = temporary_path(path, ".npz")
        np.savez(
            tmp,
            format=np.array(FORMAT),
            version=np.int64(FORMAT_VERSION),
            labels=self.labels,
            weights=self.weights,
            meta=np.array(meta),
        )
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> ControllerNetwork:
        """Read a network written by :meth:`save`.

        Raises:
            FileFormatError: The file is missing, damaged, or not a saved network.
        """
        from oscar_kit.files import read_npz, read_npz_meta

        where = f"{str(path)!r}"
        data = read_npz(path, "network file")
        if "format" not in data or str(data["format"]) != FORMAT:
            raise FileFormatError(f"{where} is not a saved {FORMAT}")
        try:
            version = int(data["version"])
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"network file {where} has no valid format version") from exc
        if version != FORMAT_VERSION:
            raise FileFormatError(
                f"{where} has format version {version}; this oscar_kit reads version "
                f"{FORMAT_VERSION}"
            )
        meta = read_npz_meta(data, path, "network file")
        try:
            return cls(
                np.asarray(data["labels"], dtype=np.int64),
                np.asarray(data["weights"], dtype=np.float64),
                meta["stage"],
                meta["metadata"],
                float(meta.get("input_scale", 1.0)),
                float(meta.get("output_scale", 1.0)),
            )
        except InvalidArgument as exc:
            raise FileFormatError(f"network file {where} holds an invalid network: {exc}") from exc
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(
                f"network file {where} is missing or has malformed fields: {exc!r}"
            ) from exc


__all__ = [
    "FORMAT",
    "N_HIDDEN",
    "N_OUTPUTS",
    "N_UNITS",
    "STAGES",
    "ControllerNetwork",
    "check_scale",
    "decode_neurons",
    "forward",
    "sigmoid",
    "widen_labels",
]
