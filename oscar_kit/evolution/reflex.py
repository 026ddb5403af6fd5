"""Teaching an evolved network to avoid: CMA-ES on its sensor weights alone (*beyond the paper*).

SANE and the polish teach the networks to reach, not to avoid: they collide about as often as
the blind DLS baseline (``docs/recipes.md``, "Why the networks collide"). Collisions are rare
in the training trials (the box lies in the straight path in about one trial in eight), so a
search over all the weights trades them against reaching and keeps the reaching. The reflex
stage searches only the weights from the sensors to the hidden units, so that free space is
left alone:

* every hidden unit's sensor weights may move only across the all-clear reading. Under the
  paper's ``"distance"`` reading a clear sensor reads the range (10 cm), so each unit keeps the
  sum of its sensor weights; under ``"proximity"`` a clear sensor reads 0 and every sensor
  weight is free. A layout with a constant input (``bias_input``) adds the constant's weights
  to the search, under the same rule: a unit's input when every sensor is clear is held, so
  its sensor weights may all grow while its constant's weight falls, and it then reacts to a
  near reading on any sensor. Wherever no sensor sees anything, the network acts exactly as
  before;
* the network is first rewritten with one gene per unit (every sensor-to-hidden weight
  exists; :meth:`~oscar_kit.network.ControllerNetwork.from_matrices`), its connections and
  output weights as they were;
* ``reflex_sensors`` may turn the sensors to another layout of the same reading, e.g.
  ``"paper_camera"``: the hand frame, whose sensors turn with the hand, or ``"camera_20cm"``,
  which also sees twice as far. It may also have more sensors than the network: the
  network's are read as its first ones, and the rest start at weight 0 (``"arm_camera"``
  grows a ``paper_camera`` network's six hand sensors by the forearm's eight). The network
  then records that layout and is replayed under it. Under ``"distance"`` another range first
  scales the sensor weights by the ratio of the ranges (a clear sensor reads the range), so
  free space is unchanged;
* each CMA-ES generation scores its candidates on ``reflex_trials`` common training trials,
  drawn afresh, a share ``reflex_blocked`` of them with the box in the way: in the straight
  path of the hand (:func:`~oscar_kit.evolution.trials.box_in_the_way`), or, with
  ``reflex_blocked_rule="start_collides"``, where the start network collides (in full-arm
  mode the links' collisions too); the fitness is the run's own less ``reflex_penalty`` per
  collision;
* with ``reflex_noise_cm`` or ``reflex_dropout`` the reflex's trials (training and selection)
  read noisy sensors (:meth:`~oscar_kit.world.layout.SensorLayout.replace`), so a network is
  kept for avoiding under the noise; it records the layout without that noise;
* every ``polish_select_every`` generations the search's mean is scored on the polish's
  selection trials (training targets, natural draws), and the best network is kept: most
  trials within 10 cm without a collision (the start network is a candidate too); with
  ``reflex_keep="last"``, the last generation's mean is kept instead (the same search, so a
  finished reflex's checkpoint gives either).

The stage shares the polish's CMA-ES loop, checkpoints and resume (:mod:`.polish`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.controller import BIAS_INPUT
from oscar_kit.errors import InvalidArgument
from oscar_kit.evolution.config import REFLEX_CHOICE_KNOBS, EvolutionConfig, check_reflex_layout
from oscar_kit.evolution.polish import Polish
from oscar_kit.evolution.trials import (
    Outcomes,
    TrialRunner,
    TrialSet,
    boxes_in_the_way,
    draw_with_share,
    sample_trials,
)
from oscar_kit.network import ControllerNetwork
from oscar_kit.targets import paper_targets
from oscar_kit.task import OUTCOMES
from oscar_kit.world.layout import SensorLayout

FloatArray = npt.NDArray[np.float64]
#: Random streams of the reflex: its training trials and CMA-ES's seed.
_STREAM_REFLEX = 8
CHECKPOINT = "reflex_checkpoint.pkl"
_COLLISION = OUTCOMES.index("collision")


def reflex_layout(config: EvolutionConfig, start: ControllerNetwork) -> SensorLayout:
    """The layout the reflex reads: ``config.reflex_sensors`` (with the run's noise
    settings), or the start network's own.

    Raises:
        InvalidArgument: The layout has another number of sensors or reading than the
            network's.
    """
    if config.reflex_sensors is None:
        return start.layout
    return check_reflex_layout(config.reflex_layout, start.layout)


def training_layout(config: EvolutionConfig, layout: SensorLayout) -> SensorLayout:
    """What the reflex's own trials read: ``layout`` with the reflex's training noise
    (``reflex_noise_cm``, ``reflex_dropout``, seeded by the run's seed) if it has any, in
    place of the run's; else ``layout`` as it is."""
    if not (config.reflex_noise_cm or config.reflex_dropout):
        return layout
    return layout.replace(
        noise_cm=config.reflex_noise_cm, dropout=config.reflex_dropout, seed=config.seed
    )


def grown_inputs(w_in: FloatArray, network: SensorLayout, layout: SensorLayout) -> FloatArray:
    """The input weights ``w_in`` (hidden x inputs) of a network reading ``network``, for
    ``layout``: the offsets' and joint angles' columns as they are, the network's sensors as
    the first of the layout's, and the layout's further sensors at weight 0 (a network grown
    into a layout that sees more). Under ``"distance"`` the sensor weights are scaled by the
    ratio of the ranges, so clear sensors feed every hidden unit what they fed it before."""
    old, new = network.sensor_columns, layout.sensor_columns
    out = np.zeros((w_in.shape[0], layout.n_inputs))
    out[:, : old.start] = w_in[:, : old.start]  # the offsets
    out[:, new.start : new.start + network.n_sensors] = w_in[:, old]
    out[:, new.stop :] = w_in[:, old.stop :]  # the joint angles, if any
    if layout.reading == "distance" and layout.range_cm != network.range_cm:
        out[:, new] *= network.range_cm / layout.range_cm
    return out


class Reflex(Polish):
    """The reflex search of one primary network (see the module docstring).

    Args:
        config: The run's settings (``reflex_*`` fields; ``polish_select_trials`` and
            ``polish_select_every`` size it, and ``polish_trials`` and ``polish_popsize``
            unless ``reflex_trials`` and ``reflex_popsize`` are set).
        runner: The run's trial runner (its back-end runs the candidates; another layout
            gets its own runner on the same back-end).
        start: The network to teach (after the polish if the run has one).
        fitness: The run's per-network fitness (the penalty is added to it).
        out_dir: Where the checkpoint is written (and read on resume).
    """

    name = "reflex"
    description = "reflex (CMA-ES)"
    checkpoint = CHECKPOINT
    stream = _STREAM_REFLEX
    takes_dense = False

    def __init__(
        self,
        config: EvolutionConfig,
        runner: TrialRunner,
        start: ControllerNetwork,
        fitness: Callable[[Outcomes, int], FloatArray],
        out_dir: Path,
    ) -> None:
        if start.stage != "primary":
            raise InvalidArgument(f"the reflex teaches primary networks, not a {start.stage}")
        layout = reflex_layout(config, start)
        trained = training_layout(config, layout)
        if trained != runner.rules.sensors:
            runner = TrialRunner(
                runner.robot,
                runner.rules.replace(sensors=trained),
                runner.primary,
                runner.backend,
                config.scenes,
            )
        w_in = grown_inputs(start.w_in / start.input_scale, start.layout, layout)
        w_out = start.w_out / start.output_scale
        meta = {**start.metadata, "sensors": layout.to_dict()}
        dense = ControllerNetwork.from_matrices(w_in, w_out, start.stage, meta)
        dense = ControllerNetwork(
            dense.labels, dense.weights, start.stage, meta, start.input_scale, start.output_scale
        )
        self._w_in, self._w_out = w_in, w_out
        cols = layout.sensor_columns
        bias = [] if layout.bias_column is None else [layout.bias_column]
        #: The columns of w_in searched: the sensors' and the constant's, if the layout has
        #: one (the joint angles, if any, stay as they are).
        self._cols = np.array([*range(cols.start, cols.stop), *bias], dtype=np.int64)
        #: The all-clear input of those columns, as a unit vector (None under "proximity"
        #: without a constant: every reading is 0 when clear).
        clear = np.array(
            [layout.encode(np.array(layout.range_cm)).item()] * layout.n_sensors
            + [BIAS_INPUT] * len(bias)
        )
        norm = float(np.linalg.norm(clear))
        self._clear = None if norm == 0.0 else clear / norm
        super().__init__(config, runner, dense, fitness, out_dir)

    @staticmethod
    def generations_of(config: EvolutionConfig) -> int:
        return config.reflex_generations

    @property
    def settings(self) -> dict[str, Any]:
        """The search's knobs (``reflex_keep`` chooses among its means and is not one)."""
        return {
            k: v for k, v in self.config.reflex_settings().items() if k not in REFLEX_CHOICE_KNOBS
        }

    @property
    def keep(self) -> str:
        return self.config.reflex_keep

    @property
    def sigma(self) -> float:
        return self.config.reflex_sigma

    @property
    def popsize(self) -> int:
        return self.config.reflex_candidates

    @property
    def penalty(self) -> float:
        """Subtracted from a candidate's fitness per collision (``reflex_penalty``; the
        polish's ``polish_penalty`` does not apply here)."""
        return self.config.reflex_penalty

    def start_point(self) -> FloatArray:
        """The start network's sensor-to-hidden weights (16 x sensors, then the constant's
        column if the layout has one), flat."""
        return self._w_in[:, self._cols].ravel().copy()

    def sensor_weights(self, points: FloatArray) -> FloatArray:
        """The sensor weights of search points (rows): the start's, moved by the points'
        step across the all-clear reading only. Shape (points, 16, sensors), and one more
        column for the constant if the layout has one."""
        start = self._w_in[:, self._cols]
        step = np.asarray(points, dtype=np.float64).reshape(-1, *start.shape) - start
        if self._clear is not None:
            step = step - (step @ self._clear)[..., None] * self._clear
        return start + step

    def _matrices(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        sensors = self.sensor_weights(points)
        w_in = np.repeat(self._w_in[None], len(sensors), axis=0)
        w_in[:, :, self._cols] = sensors
        w_out = np.broadcast_to(self._w_out, (len(sensors), *self._w_out.shape))
        return w_in * self.start.input_scale, w_out * self.start.output_scale

    def network(self, point: FloatArray, metadata: dict[str, Any]) -> ControllerNetwork:
        w_in = self._w_in.copy()
        w_in[:, self._cols] = self.sensor_weights(point)[0]
        s = self.start
        dense = ControllerNetwork.from_matrices(w_in, self._w_out, s.stage, metadata)
        return ControllerNetwork(
            dense.labels, dense.weights, s.stage, metadata, s.input_scale, s.output_scale
        )

    def trials(self, generation: int) -> TrialSet:
        """``reflex_trials`` training trials of a generation: the first ``reflex_blocked``
        share with the box in the way, the rest natural draws.

        Candidate ``j`` is drawn from its own generator ``(seed, 8, generation, j)`` (so the
        starts are drawn in batches): candidates ``0 .. n_free - 1`` are the natural trials;
        the blocked ones are the first candidates from ``n_free`` on whose box lies in the
        straight path of the hand (:func:`~oscar_kit.evolution.trials.box_in_the_way`), or on
        which the start network collides (``reflex_blocked_rule="start_collides"``).
        """
        cfg = self.config

        def draw(lo: int, hi: int) -> TrialSet:
            rngs = [
                np.random.default_rng([cfg.seed, _STREAM_REFLEX, generation, j])
                for j in range(lo, hi)
            ]
            return sample_trials(self.runner.robot, paper_targets().train, rngs, self.runner)

        what = "with the box in the way (reflex_blocked)"
        return draw_with_share(
            draw, cfg.reflex_trial_count, cfg.reflex_blocked, self._in_the_way, what
        )

    def _in_the_way(self, pool: TrialSet) -> npt.NDArray[np.bool_]:
        """Which trials of ``pool`` have the box in the way (``reflex_blocked_rule``): in the
        straight path of the hand, or where the start network collides."""
        if self.config.reflex_blocked_rule == "hand_path":
            return boxes_in_the_way(self.runner, pool)
        w_in, w_out = self._matrices(self.start_point()[None])
        ends = self.runner.run_matrices(w_in[0], w_out[0], pool, "primary")
        return np.asarray(ends.outcome == _COLLISION)


__all__ = ["CHECKPOINT", "Reflex", "grown_inputs", "reflex_layout", "training_layout"]
