"""The six proximity sensors on one hand (Moriarty & Miikkulainen 1996, §4.2; design §3).

Each sensor is a ray along a world axis that starts on the surface of the hand sphere and reports
the distance to the first obstacle or floor surface it meets, up to a range of 10 cm. Readings
are in centimetres (the paper's unit, used at the observation boundary only); a sensor that sees
nothing within range reads exactly the range, 10.0 cm. A ray that starts inside a solid reads 0.

:class:`ProximitySensors` is one hand in one scene: a batch of one over the batched sensors of
:mod:`oscar_kit.world.sensors`, where the rule is written.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument, as_float_array
from oscar_kit.scene import Scene
from oscar_kit.world.sensors import (
    HAND_RADIUS_M,
    SENSOR_DIRECTIONS,
    SENSOR_NAMES,
    SENSOR_RANGE_M,
    BatchSensors,
    ray_mesh_distance,
)

FloatArray = npt.NDArray[np.float64]
_SCENE0 = np.zeros(1, dtype=np.int64)


class ProximitySensors:
    """Six world-axis range sensors on the hand sphere.

    Args:
        scene: The obstacles and floor the sensors see (every obstacle, whatever the collision
            mode).
        hand_radius_m: Radius of the hand sphere the rays start from [m].
        range_m: Sensor range [m].
    """

    def __init__(
        self, scene: Scene, hand_radius_m: float = HAND_RADIUS_M, range_m: float = SENSOR_RANGE_M
    ) -> None:
        if not (np.isfinite(hand_radius_m) and hand_radius_m >= 0.0):
            raise InvalidArgument(f"hand_radius_m must be >= 0 [m], got {hand_radius_m!r}")
        if not (np.isfinite(range_m) and range_m > 0.0):
            raise InvalidArgument(f"range_m must be > 0 [m], got {range_m!r}")
        self.scene = scene
        self.hand_radius_m = float(hand_radius_m)
        self.range_m = float(range_m)
        self._batch: BatchSensors | None = None

    @property
    def batch(self) -> BatchSensors:
        """The batched sensors of this one scene (built on first use)."""
        if self._batch is None:
            self._batch = BatchSensors([self.scene], self.hand_radius_m, self.range_m)
        return self._batch

    @property
    def range_cm(self) -> float:
        """The reading of a clear sensor [cm] (exactly 10.0 for the paper's range)."""
        return self.batch.range_cm

    def distances_m(self, hand_position: npt.ArrayLike) -> FloatArray:
        """Uncapped distances [m] along the six rays (``inf`` when a ray meets nothing)."""
        p = as_float_array(hand_position, "hand_position [m]")
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InvalidArgument(
                f"hand_position must be 3 finite numbers [m], got {hand_position!r}"
            )
        return self.batch.distances_m(p[None, :], _SCENE0)[0]

    def read_m(self, hand_position: npt.ArrayLike) -> FloatArray:
        """Sensor distances [m] for a hand centred at ``hand_position`` [m]; range when clear."""
        return np.minimum(self.distances_m(hand_position), self.range_m)

    def read_cm(self, hand_position: npt.ArrayLike) -> FloatArray:
        """Sensor readings [cm], exactly ``range_cm`` (10.0) when nothing is within range."""
        return np.minimum(self.distances_m(hand_position) * 100.0, self.range_cm)


__all__ = [
    "HAND_RADIUS_M",
    "SENSOR_DIRECTIONS",
    "SENSOR_NAMES",
    "SENSOR_RANGE_M",
    "ProximitySensors",
    "ray_mesh_distance",
]
