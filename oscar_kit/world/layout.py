"""Sensor layouts as data: which range sensors an arm carries, where, and how they read.

The paper's arm has six proximity sensors on the hand, along the world axes (§4.2); its §6
names the next step, "infrared sensors ... placed along the robot arm to prevent collisions
with the entire arm", and sensor noise as what simulation misses. A :class:`SensorLayout` is a
list of :class:`SensorSite`: a point on one of the arm's collision bodies (the hand sphere, or a
link's capsule, at a position along its axis) with a set of ray directions, in world axes or
in the body's frame. Every ray starts on the body's surface (the point plus the body's radius
along the ray) and reads the distance to the first obstacle or floor surface it meets, in cm,
up to the layout's range; a ray that sees nothing reads exactly the range. Noise (Gaussian, in
cm) and dropout (a missed reading, which reads the range) are options of the layout, off by
default, and seeded per trial.

:data:`LAYOUTS` holds the shipped layouts: ``paper`` (the six hand sensors, the paper's input)
and ``arm`` (``paper`` plus two rings of four sensors on the forearm; chosen by measurement,
``docs/sensor_layouts.md``). The sensor model itself is written once, in
:class:`LayoutSensors`; the paper layout runs on :class:`~oscar_kit.world.sensors.BatchSensors`
(and its compiled twin), which it equals bit for bit.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from oscar_kit.controller import BIAS_INPUT, OFFSET_CAPS, TARGET_CAP_CM, OffsetCap
from oscar_kit.errors import InvalidArgument, UnknownName
from oscar_kit.scene import Scene
from oscar_kit.world.sensors import (
    SENSOR_DIRECTIONS,
    SENSOR_NAMES,
    SENSOR_RANGE_M,
    SceneBoxes,
    mesh_distances,
    scene_groups,
    slab_distances,
)

FloatArray = npt.NDArray[np.float64]
#: Joint angles a layout with ``joint_inputs`` adds to the inputs: the controlled joints 1-3.
N_JOINT_INPUTS = 3
IntArray = npt.NDArray[np.int64]
Frame = Literal["world", "body"]
Reading = Literal["distance", "proximity"]
#: How a layout's sensors report: ``"distance"`` (the paper's: the distance to the obstacle,
#: the range when clear) or ``"proximity"`` (the range minus that distance: 0 when clear).
READINGS: tuple[Reading, ...] = ("distance", "proximity")

#: The paper's six directions: world −x, +x, −y, +y, +z, −z.
WORLD_SIX: tuple[tuple[float, float, float], ...] = tuple(
    (float(d[0]), float(d[1]), float(d[2])) for d in SENSOR_DIRECTIONS
)
#: Four directions across a link (its body frame's ±x, ±y; the link's axis is its z).
ACROSS_FOUR: tuple[tuple[float, float, float], ...] = (
    (1.0, 0.0, 0.0),
    (-1.0, 0.0, 0.0),
    (0.0, 1.0, 0.0),
    (0.0, -1.0, 0.0),
)


@dataclass(frozen=True)
class SensorSite:
    """A set of range sensors at one point of one collision body.

    Attributes:
        name: The site's name (sensor names are ``"<name>:<i>"``; the paper's hand sensors keep
            their names, behind, front, ...).
        body: The collision body it sits on (``"hand"``, ``"link2"`` = upper arm, ``"link3"``
            = forearm, ...).
        along: Position along the body's axis, -1 (its start) .. 1 (its end); 0 is its centre.
        directions: Unit ray directions.
        frame: ``"world"`` (directions in world axes, as the paper's) or ``"body"`` (in the
            body's frame; they turn with the link).
    """

    name: str
    body: str
    along: float = 0.0
    directions: tuple[tuple[float, float, float], ...] = WORLD_SIX
    frame: Frame = "world"

    def __post_init__(self) -> None:
        if not self.name or ":" in self.name:
            raise InvalidArgument(f"a sensor site needs a name without ':', got {self.name!r}")
        if not (math.isfinite(self.along) and -1.0 <= self.along <= 1.0):
            raise InvalidArgument(f"along must be in [-1, 1], got {self.along!r}")
        if self.frame not in ("world", "body"):
            raise UnknownName("sensor frame", self.frame, ("world", "body"))
        d = np.asarray(self.directions, dtype=np.float64)
        if d.ndim != 2 or d.shape[1] != 3 or not len(d):
            raise InvalidArgument(
                f"directions must be a list of 3-vectors, got {self.directions!r}"
            )
        if not np.allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-9):
            raise InvalidArgument(
                f"sensor directions must be unit vectors, got {self.directions!r}"
            )
        object.__setattr__(
            self, "directions", tuple((float(r[0]), float(r[1]), float(r[2])) for r in d)
        )
        object.__setattr__(self, "along", float(self.along))


@dataclass(frozen=True)
class SensorLayout:
    """The range sensors of an arm, their range and how they fail.

    Attributes:
        name: The layout's name.
        sites: The sensor sites, in observation order.
        range_m: Range of every sensor [m] (a clear sensor reads the range in cm).
        noise_cm: Standard deviation of Gaussian noise added to each reading [cm] (0: none);
            readings stay within [0, range].
        dropout: Probability that a reading is missed (it then reads the range).
        noise_when_clear: Whether a sensor that sees nothing gets the noise too (``True``,
            the default: every reading does, so half the clear readings fall below the range
            by the noise's size). ``False``: a clear sensor reads exactly the range, as a
            ranging sensor that reports "no return" does, and only the distances of what is
            seen are noisy (dropout still applies to every reading).
        seed: Seed of the noise; each trial draws from its own stream, keyed on this seed and
            the trial (its start, target and scene), so a trial's noise does not depend on the
            batch it runs in.
        reading: What a sensor reports (:data:`READINGS`): ``"distance"``, the paper's (the
            distance in cm, the range when nothing is seen), or ``"proximity"``, the range
            minus that distance (0 when clear, the range at contact; *beyond the paper*). A
            network reads the same geometry either way; under ``"proximity"`` a clear sensor
            adds nothing to a hidden unit, so the weights that react to an obstacle are not
            also the hidden units' constant input in free space (``docs/recipes.md``). Noise
            and dropout act on the distance, before the reading is formed.
        joint_inputs: The controllers also read the controlled joints' angles [rad], after
            the sensors (*beyond the paper*).
        offset_cap: How the target offset is capped (:data:`~oscar_kit.controller.OffsetCap`):
            ``"components"``, the paper's, or ``"direction"`` (*beyond the paper*).
        offset_cap_cm: The cap itself [cm]: the paper's 10 cm
            (:data:`~oscar_kit.controller.TARGET_CAP_CM`), or another (*beyond the paper*: a
            larger cap tells the networks more of how far a far target is).
        bias_input: The controllers also read a constant :data:`BIAS_INPUT`, their last input
            (*beyond the paper*, whose networks have no bias: a clear sensor's reading is
            their only constant, and it changes when an obstacle is seen).
        read_range_m: ``None``, or the longer range [m] of the sensors these readings are
            capped from (:meth:`cap_readings`): a secondary that reads its primary's sensors
            nearer, as the two-stage protocol runs it (:meth:`reading_nearer`). Noise then
            acts at the longer range, before the cap, as in
            :class:`~oscar_kit.controller.TwoStageController`. Noise-free, the capped readings
            are the readings at this range (a proximity to rounding), which are read instead.
    """

    name: str
    sites: tuple[SensorSite, ...]
    range_m: float = SENSOR_RANGE_M
    noise_cm: float = 0.0
    dropout: float = 0.0
    seed: int = 0
    reading: Reading = "distance"
    joint_inputs: bool = False
    offset_cap: OffsetCap = "components"
    bias_input: bool = False
    noise_when_clear: bool = True
    offset_cap_cm: float = TARGET_CAP_CM
    read_range_m: float | None = None
    _names: tuple[str, ...] = field(default=(), init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.sites:
            raise InvalidArgument("a sensor layout needs at least one site")
        if len({s.name for s in self.sites}) != len(self.sites):
            raise InvalidArgument("sensor site names must be unique")
        if not (math.isfinite(self.range_m) and self.range_m > 0.0):
            raise InvalidArgument(f"range_m must be > 0 [m], got {self.range_m!r}")
        if self.read_range_m is not None and not (
            isinstance(self.read_range_m, (int, float))
            and math.isfinite(self.read_range_m)
            and self.read_range_m > self.range_m
        ):
            raise InvalidArgument(
                f"read_range_m must be None or a range [m] longer than range_m "
                f"({self.range_m!r}), got {self.read_range_m!r}"
            )
        if not (math.isfinite(self.noise_cm) and self.noise_cm >= 0.0):
            raise InvalidArgument(f"noise_cm must be >= 0 [cm], got {self.noise_cm!r}")
        if not (math.isfinite(self.dropout) and 0.0 <= self.dropout < 1.0):
            raise InvalidArgument(f"dropout must be a probability in [0, 1), got {self.dropout!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InvalidArgument(f"seed must be an integer >= 0, got {self.seed!r}")
        if self.reading not in READINGS:
            raise UnknownName("sensor reading", self.reading, list(READINGS))
        if not isinstance(self.joint_inputs, bool):
            raise InvalidArgument(f"joint_inputs must be True or False, got {self.joint_inputs!r}")
        if self.offset_cap not in OFFSET_CAPS:
            raise UnknownName("offset cap", self.offset_cap, list(OFFSET_CAPS))
        if not isinstance(self.bias_input, bool):
            raise InvalidArgument(f"bias_input must be True or False, got {self.bias_input!r}")
        if not (
            isinstance(self.offset_cap_cm, (int, float))
            and not isinstance(self.offset_cap_cm, bool)
            and math.isfinite(self.offset_cap_cm)
            and self.offset_cap_cm > 0.0
        ):
            raise InvalidArgument(
                f"offset_cap_cm must be a number > 0 [cm] (the paper's: {TARGET_CAP_CM}), "
                f"got {self.offset_cap_cm!r}"
            )
        object.__setattr__(self, "offset_cap_cm", float(self.offset_cap_cm))
        if not isinstance(self.noise_when_clear, bool):
            raise InvalidArgument(
                f"noise_when_clear must be True or False, got {self.noise_when_clear!r}"
            )
        names: list[str] = []
        for site in self.sites:
            if site.body == "hand" and site.directions == WORLD_SIX and site.frame == "world":
                names.extend(SENSOR_NAMES if site.name == "hand" else ())
                if site.name == "hand":
                    continue
            names.extend(f"{site.name}:{i}" for i in range(len(site.directions)))
        object.__setattr__(self, "_names", tuple(names))

    @property
    def n_sensors(self) -> int:
        """Number of sensors (readings per observation)."""
        return sum(len(s.directions) for s in self.sites)

    @property
    def n_joint_inputs(self) -> int:
        """Joint angles the controllers read (:attr:`joint_inputs`): 3 or 0."""
        return N_JOINT_INPUTS if self.joint_inputs else 0

    @property
    def n_inputs(self) -> int:
        """Network inputs under this layout: the 3 offset components, the sensors, the joint
        angles if :attr:`joint_inputs`, then the constant if :attr:`bias_input`."""
        return 3 + self.n_sensors + self.n_joint_inputs + int(self.bias_input)

    @property
    def bias_column(self) -> int | None:
        """The network input that is the constant :data:`BIAS_INPUT` (the last), or ``None``
        without :attr:`bias_input`."""
        return self.n_inputs - 1 if self.bias_input else None

    @property
    def sensor_columns(self) -> slice:
        """The network inputs that are range sensors: ``slice(3, 3 + n_sensors)``."""
        return slice(3, 3 + self.n_sensors)

    @property
    def sensor_names(self) -> tuple[str, ...]:
        """The sensors' names, in observation order."""
        return self._names

    @property
    def is_paper(self) -> bool:
        """Whether these are the paper's six hand sensors, noise-free (the compiled path)."""
        return self.without_noise() == PAPER_LAYOUT and self.noise_cm == 0 and self.dropout == 0

    @property
    def paper_geometry(self) -> bool:
        """Whether these are the paper's six hand sensors, noise-free, in either reading
        and under any name (the compiled hand-mode path, which applies the reading itself)."""
        return self.paper_sensor_frame == "world"

    @property
    def paper_sensor_frame(self) -> Frame | None:
        """The frame of the paper's six hand sensors if these are they, noise-free, in either
        reading and under any name: ``"world"`` (world axes, ``paper``) or ``"body"`` (the
        hand's frame, ``paper_camera``); else ``None``. The compiled hand-mode paths read both
        and apply the reading themselves."""
        if self.noisy or len(self.sites) != 1:
            return None
        site = self.sites[0]
        plain = replace(
            self.without_noise(),
            name=PAPER_LAYOUT.name,
            reading="distance",
            joint_inputs=False,
            offset_cap="components",
            offset_cap_cm=TARGET_CAP_CM,
            bias_input=False,
            sites=(replace(site, frame="world"),),
        )
        return site.frame if plain == PAPER_LAYOUT else None

    @property
    def hand_six_frame(self) -> Frame | None:
        """:attr:`paper_sensor_frame` at any range: the six hand sensors the compiled
        hand-mode paths read (they take the range from the layout, and append the joint
        angles and the constant themselves if :attr:`joint_inputs`, :attr:`bias_input`)."""
        return replace(self, range_m=PAPER_LAYOUT.range_m).paper_sensor_frame

    @property
    def noisy(self) -> bool:
        """Whether readings get noise or dropout."""
        return self.noise_cm > 0.0 or self.dropout > 0.0

    @property
    def range_cm(self) -> float:
        """The reading of a clear sensor [cm] (exactly 10.0 for the paper's 10 cm)."""
        return round(self.range_m * 100.0, 9)

    def encode(self, distance_cm: FloatArray) -> FloatArray:
        """The readings the controllers see, from the sensors' distances [cm] (the range when
        clear): the distances themselves, or ``range - distance`` under ``"proximity"``."""
        if self.reading == "distance":
            return distance_cm
        return self.range_cm - distance_cm

    def without_noise(self) -> SensorLayout:
        """The same sensors, noise-free."""
        return replace(
            self, noise_cm=0.0, dropout=0.0, seed=0, noise_when_clear=True, read_range_m=None
        )

    def reading_nearer(self, longer: SensorLayout) -> SensorLayout:
        """This layout's readings as the two-stage protocol gives them behind a primary that
        reads ``longer`` (a layout this one :meth:`shortens`): ``longer``'s sensors, noise and
        seed, read at this range, capped from ``longer``'s under noise
        (:attr:`read_range_m`).

        Raises:
            InvalidArgument: This layout does not shorten ``longer``.
        """
        if not self.shortens(longer):
            raise InvalidArgument(
                f"sensor layout {self.name!r} ({self.range_cm:g} cm) is not {longer.name!r} "
                f"({longer.range_cm:g} cm) read at a shorter range"
            )
        return replace(longer, name=self.name, range_m=self.range_m, read_range_m=longer.range_m)

    def read_longer(self) -> SensorLayout:
        """The sensors these readings are capped from (:attr:`read_range_m`), or this layout."""
        if self.read_range_m is None:
            return self
        return replace(self, range_m=self.read_range_m, read_range_m=None)

    def range_sensors(self) -> SensorLayout:
        """The same range sensors without the joint inputs and the constant, and with the
        paper's offset cap (what a sensor reader reads)."""
        paper_cap = self.offset_cap == "components" and self.offset_cap_cm == TARGET_CAP_CM
        if not self.joint_inputs and paper_cap and not self.bias_input:
            return self
        return replace(
            self,
            joint_inputs=False,
            offset_cap="components",
            offset_cap_cm=TARGET_CAP_CM,
            bias_input=False,
        )

    def extends(self, other: SensorLayout) -> bool:
        """Whether this layout reads everything ``other`` does and more sensors after it:
        ``other``'s sites first, then further ones, with the same range, reading, offset cap
        and further inputs (names and noise aside). A network of ``other`` then reads its own
        inputs here, with the added sensors' columns after its sensors
        (:func:`oscar_kit.network.widen_labels`)."""
        n = len(other.sites)
        if len(self.sites) <= n or self.sites[:n] != other.sites:
            return False
        return replace(self.without_noise(), name=other.name, sites=other.sites) == (
            other.without_noise()
        )

    def at_range(self, range_m: float) -> SensorLayout:
        """The same sensors read at another range [m], named ``"<name>@<range>cm"``: the view
        of a network that reads this layout's sensors nearer (:meth:`shortens`)."""
        return replace(self, name=f"{self.name}@{100.0 * range_m:g}cm", range_m=float(range_m))

    def shortens(self, other: SensorLayout) -> bool:
        """Whether this layout is ``other`` read at a shorter range (names and noise aside).
        Its readings are then ``other``'s capped to this range (:meth:`cap_readings`): a
        controller that reads this layout can run behind one that reads ``other``, as a
        10 cm secondary behind a 20 cm primary."""
        if self.range_m >= other.range_m:
            return False
        nearer = other.at_range(self.range_m).without_noise()
        return replace(nearer, name=self.name) == self.without_noise()

    def cap_readings(self, readings: FloatArray, longer: SensorLayout) -> FloatArray:
        """This layout's readings [cm] from those of ``longer``, a layout this one
        :meth:`shortens` (or the same sensors): a distance is capped to this range; a
        proximity loses the ranges' difference, down to 0 (equal to rounding). Exact for
        noise-free sensors and for noise on every reading; with ``noise_when_clear=False`` a
        distance that only the longer range sees keeps its noise below the cap.

        Raises:
            InvalidArgument: This layout does not shorten ``longer``.
        """
        if (self.sites, self.range_m, self.reading) == (
            longer.sites,
            longer.range_m,
            longer.reading,
        ):
            return readings
        if not self.shortens(longer):
            raise InvalidArgument(
                f"sensor layout {self.name!r} ({self.range_cm:g} cm) is not {longer.name!r} "
                f"({longer.range_cm:g} cm) read at a shorter range: its readings cannot be "
                "capped from that layout's"
            )
        if self.reading == "distance":
            return np.minimum(readings, self.range_cm)
        return np.maximum(readings - (longer.range_cm - self.range_cm), 0.0)

    def replace(self, **changes: Any) -> SensorLayout:
        """This layout with some settings changed (e.g. ``noise_cm=1.0, dropout=0.05``)."""
        return replace(self, **changes)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        """The layout as a JSON-ready dict (:meth:`from_dict` reads it back)."""
        return {
            "name": self.name,
            "sites": [
                {
                    "name": s.name,
                    "body": s.body,
                    "along": s.along,
                    "directions": [list(d) for d in s.directions],
                    "frame": s.frame,
                }
                for s in self.sites
            ],
            "range_m": self.range_m,
            "noise_cm": self.noise_cm,
            "dropout": self.dropout,
            "seed": self.seed,
            # Written only when not the paper's, so older layouts' dicts stay as they were.
            **({"reading": self.reading} if self.reading != "distance" else {}),
            **({"joint_inputs": True} if self.joint_inputs else {}),
            **({"offset_cap": self.offset_cap} if self.offset_cap != "components" else {}),
            **({"bias_input": True} if self.bias_input else {}),
            **({"noise_when_clear": False} if not self.noise_when_clear else {}),
            **(
                {"offset_cap_cm": self.offset_cap_cm} if self.offset_cap_cm != TARGET_CAP_CM else {}
            ),
            **({"read_range_m": self.read_range_m} if self.read_range_m is not None else {}),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SensorLayout:
        """A layout from :meth:`to_dict`'s dict."""
        try:
            sites = tuple(
                SensorSite(
                    str(s["name"]),
                    str(s["body"]),
                    float(s.get("along", 0.0)),
                    tuple((float(d[0]), float(d[1]), float(d[2])) for d in s["directions"]),
                    s.get("frame", "world"),
                )
                for s in data["sites"]
            )
            return cls(
                str(data["name"]),
                sites,
                float(data.get("range_m", SENSOR_RANGE_M)),
                float(data.get("noise_cm", 0.0)),
                float(data.get("dropout", 0.0)),
                int(data.get("seed", 0)),
                data.get("reading", "distance"),
                data.get("joint_inputs", False),
                data.get("offset_cap", "components"),
                data.get("bias_input", False),
                data.get("noise_when_clear", True),
                data.get("offset_cap_cm", TARGET_CAP_CM),
                data.get("read_range_m"),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidArgument(f"not a sensor layout: {exc}") from exc


#: The paper's six hand sensors (§4.2).
PAPER_LAYOUT = SensorLayout("paper", (SensorSite("hand", "hand"),))

#: The arm layout: the paper's hand sensors and four sensors across the forearm at its middle
#: and four at its wrist end (body frames: they turn with the link), 17 inputs. Of the blind
#: DLS baseline's full-arm collisions it sees 67% before the hit (the paper's six: 36%; a ring
#: on the upper arm as well adds none); ``docs/sensor_layouts.md``.
ARM_LAYOUT = SensorLayout(
    "arm",
    (
        SensorSite("hand", "hand"),
        SensorSite("forearm", "link3", 0.0, ACROSS_FOUR, "body"),
        SensorSite("wrist", "link3", 0.9, ACROSS_FOUR, "body"),
    ),
)

#: The arm layout with the hand's six sensors along the hand (camera) frame's axes, as in
#: ``paper_camera`` (the rings are in their link's frame in both): the layout a full-arm
#: reflex can grow a ``paper_camera`` network into (``docs/sensor_layouts.md``).
ARM_CAMERA_LAYOUT = SensorLayout(
    "arm_camera",
    (
        SensorSite("hand", "hand", 0.0, WORLD_SIX, "body"),
        SensorSite("forearm", "link3", 0.0, ACROSS_FOUR, "body"),
        SensorSite("wrist", "link3", 0.9, ACROSS_FOUR, "body"),
    ),
)

#: The paper's six hand sensors with twice the range (20 cm): an experiment on how far the
#: hand must see to avoid what it hits (*beyond the paper*, which fixes 10 cm; ``recipes.md``).
PAPER_20CM_LAYOUT = SensorLayout("paper_20cm", (SensorSite("hand", "hand"),), range_m=0.20)

#: The paper's six hand sensors along the hand (camera) frame's axes instead of the world's:
#: the frame the target offset is read in, so that "the obstacle is in front" and "the target
#: is in front" are the same input direction whatever the arm's pose. The paper names the
#: sensors' directions with the same x, y, z as the camera-based offset and leaves their frame
#: open; the toolkit's design fixes world axes (``paper``), and this layout measures the
#: other reading (``docs/recipes.md``).
PAPER_CAMERA_LAYOUT = SensorLayout(
    "paper_camera", (SensorSite("hand", "hand", 0.0, WORLD_SIX, "body"),)
)

#: The paper's six hand sensors reporting proximity (10 cm minus the distance: 0 when clear)
#: instead of the distance (*beyond the paper*, which reports the distance; ``recipes.md``).
PAPER_PROXIMITY_LAYOUT = SensorLayout(
    "paper_proximity", (SensorSite("hand", "hand"),), reading="proximity"
)

#: ``paper_camera`` reporting proximity.
CAMERA_PROXIMITY_LAYOUT = SensorLayout(
    "camera_proximity", (SensorSite("hand", "hand", 0.0, WORLD_SIX, "body"),), reading="proximity"
)

#: ``paper_camera`` seeing twice and three times as far: how far the hand must see to avoid
#: what it hits at 5° a move (*beyond the paper*, which fixes 10 cm; ``recipes.md``).
CAMERA_20CM_LAYOUT = PAPER_CAMERA_LAYOUT.replace(name="camera_20cm", range_m=0.20)
CAMERA_30CM_LAYOUT = PAPER_CAMERA_LAYOUT.replace(name="camera_30cm", range_m=0.30)
#: ``arm_camera`` seeing twice as far, the rings too: most of the whole arm's collisions are
#: unseen at 10 cm one move before they happen (*beyond the paper*; ``sensor_layouts.md``).
ARM_CAMERA_20CM_LAYOUT = ARM_CAMERA_LAYOUT.replace(name="arm_camera_20cm", range_m=0.20)
#: ``arm_camera_20cm`` with a ring of four more across the upper arm, at its middle: with the
#: 20 cm rays the sensorless upper arm is the body the reflex's networks hit most often
#: (*beyond the paper*; an experiment, ``sensor_layouts.md``).
ARM_UPPER_CAMERA_20CM_LAYOUT = ARM_CAMERA_20CM_LAYOUT.replace(
    name="arm_upper_camera_20cm",
    sites=(
        *ARM_CAMERA_20CM_LAYOUT.sites,
        SensorSite("upper_arm", "link2", 0.0, ACROSS_FOUR, "body"),
    ),
)

#: The paper's six hand sensors and the three controlled joints' angles: 12 inputs (*beyond
#: the paper*; the "extra inputs" of ``docs/recipes.md``, for the far starts).
PAPER_JOINTS_LAYOUT = PAPER_LAYOUT.replace(name="paper_joints", joint_inputs=True)
#: ``paper_camera`` and the three controlled joints' angles (the reflex's layout after a
#: ``paper_joints`` primary).
CAMERA_JOINTS_LAYOUT = PAPER_CAMERA_LAYOUT.replace(name="camera_joints", joint_inputs=True)

#: The paper's inputs with the target offset capped as a whole, keeping its direction
#: (``offset_cap="direction"``; *beyond the paper*, ``docs/recipes.md``), and ``paper_camera``
#: so capped (the reflex's layout after a ``paper_direction`` primary).
PAPER_DIRECTION_LAYOUT = PAPER_LAYOUT.replace(name="paper_direction", offset_cap="direction")
CAMERA_DIRECTION_LAYOUT = PAPER_CAMERA_LAYOUT.replace(
    name="camera_direction", offset_cap="direction"
)

#: The paper's inputs and a constant input (``bias_input``; *beyond the paper*, whose networks
#: have no bias; ``docs/recipes.md``), and ``paper_camera`` with it (the reflex's layout after
#: a ``paper_bias`` primary).
PAPER_BIAS_LAYOUT = PAPER_LAYOUT.replace(name="paper_bias", bias_input=True)
CAMERA_BIAS_LAYOUT = PAPER_CAMERA_LAYOUT.replace(name="camera_bias", bias_input=True)

#: The paper's inputs with the target offset capped at 30 cm instead of 10 (``offset_cap_cm``;
#: *beyond the paper*, which caps at 10 cm; ``docs/recipes.md``), and ``paper_camera`` with it
#: (the reflex's layout after a ``paper_cap30`` primary).
PAPER_CAP30_LAYOUT = PAPER_LAYOUT.replace(name="paper_cap30", offset_cap_cm=30.0)
CAMERA_CAP30_LAYOUT = PAPER_CAMERA_LAYOUT.replace(name="camera_cap30", offset_cap_cm=30.0)

#: The shipped layouts by name.
LAYOUTS: dict[str, SensorLayout] = {
    "paper": PAPER_LAYOUT,
    "arm": ARM_LAYOUT,
    "arm_camera": ARM_CAMERA_LAYOUT,
    "paper_20cm": PAPER_20CM_LAYOUT,
    "paper_camera": PAPER_CAMERA_LAYOUT,
    "paper_proximity": PAPER_PROXIMITY_LAYOUT,
    "camera_proximity": CAMERA_PROXIMITY_LAYOUT,
    "camera_20cm": CAMERA_20CM_LAYOUT,
    "camera_30cm": CAMERA_30CM_LAYOUT,
    "arm_camera_20cm": ARM_CAMERA_20CM_LAYOUT,
    "arm_upper_camera_20cm": ARM_UPPER_CAMERA_20CM_LAYOUT,
    "paper_joints": PAPER_JOINTS_LAYOUT,
    "camera_joints": CAMERA_JOINTS_LAYOUT,
    "paper_direction": PAPER_DIRECTION_LAYOUT,
    "camera_direction": CAMERA_DIRECTION_LAYOUT,
    "paper_bias": PAPER_BIAS_LAYOUT,
    "camera_bias": CAMERA_BIAS_LAYOUT,
    "paper_cap30": PAPER_CAP30_LAYOUT,
    "camera_cap30": CAMERA_CAP30_LAYOUT,
}


def get_layout(layout: str | SensorLayout | Mapping[str, Any] | None) -> SensorLayout:
    """A layout from its name (:data:`LAYOUTS`), itself, its dict, or ``None`` (paper)."""
    if layout is None:
        return PAPER_LAYOUT
    if isinstance(layout, SensorLayout):
        return layout
    if isinstance(layout, str):
        if layout not in LAYOUTS:
            raise UnknownName("sensor layout", layout, tuple(LAYOUTS))
        return LAYOUTS[layout]
    if isinstance(layout, Mapping):
        return SensorLayout.from_dict(layout)
    raise InvalidArgument(
        f"a sensor layout is a name {sorted(LAYOUTS)}, a SensorLayout or its dict; "
        f"got {type(layout).__name__}"
    )


def trial_noise_keys(
    layout: SensorLayout, start_q: FloatArray, target: FloatArray, scenes: Sequence[bytes]
) -> list[list[int]]:
    """Per trial, the seed sequence of its noise stream: ``[layout.seed, trial hash...]``,
    the hash of its start, target and scene (``scenes``: each trial's
    :meth:`Scene.digest <oscar_kit.scene.Scene.digest>`), so that a trial meets the same
    noise on every path that runs it."""
    keys = []
    for q, t, s in zip(start_q, target, scenes, strict=True):
        digest = hashlib.blake2b(
            np.asarray(q, np.float64).tobytes() + np.asarray(t, np.float64).tobytes() + s,
            digest_size=16,
        ).digest()
        keys.append([layout.seed, *np.frombuffer(digest, dtype=np.uint32).tolist()])
    return keys


class LayoutSensors:
    """A sensor layout on an arm in a list of scenes: readings from the arm's body poses.

    Args:
        scenes: The scenes, indexed by the ``scene`` argument of :meth:`read_cm`.
        layout: The sensors.
        body_names: The collision bodies' names, in the order of the poses' body axis.
        body_radius: Each body's radius [m] (rays start on its surface).
    """

    def __init__(
        self,
        scenes: Sequence[Scene],
        layout: SensorLayout,
        body_names: Sequence[str],
        body_radius: FloatArray,
    ) -> None:
        self.layout = layout
        self.scenes = tuple(scenes)
        self.boxes = SceneBoxes(self.scenes)
        self.floor = np.array([s.floor for s in self.scenes])
        names = list(body_names)
        body, along, radius, dirs, in_body = [], [], [], [], []
        for site in layout.sites:
            if site.body not in names:
                raise UnknownName("sensor body", site.body, tuple(names))
            b = names.index(site.body)
            for d in site.directions:
                body.append(b)
                along.append(site.along)
                radius.append(float(body_radius[b]))
                dirs.append(d)
                in_body.append(site.frame == "body")
        self.body = np.array(body, dtype=np.int64)
        self.along = np.array(along)
        self.radius = np.array(radius)
        self.directions = np.array(dirs, dtype=np.float64)  # (S, 3)
        self.in_body = np.array(in_body, dtype=bool)
        self.range_cm = layout.range_cm
        self.range_m = layout.range_m
        self._has_mesh = np.array([bool(m) for m in self.boxes.meshes])

    def rays(
        self, rotation: FloatArray, translation: FloatArray, half_axis: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Ray origins and directions (n, S, 3) [m] from body poses ((n, bodies, 3, 3),
        (n, bodies, 3), (n, bodies, 3))."""
        b = self.body
        point = translation[:, b] + self.along[None, :, None] * half_axis[:, b]
        world = np.broadcast_to(self.directions, point.shape)
        turned = np.einsum("nsij,sj->nsi", rotation[:, b], self.directions)
        dirs = np.where(self.in_body[None, :, None], turned, world)
        return point + self.radius[None, :, None] * dirs, dirs

    def distances_m(
        self,
        origins: FloatArray,
        dirs: FloatArray,
        scene: IntArray,
        reach_m: float | None = None,
    ) -> FloatArray:
        """Uncapped distances [m] along each ray, (n, S): slab tests against the boxes, the
        floor as a plane, trimesh's ray casting against any other obstacle (only the rays
        that can meet it within ``reach_m``, when given: :func:`mesh_distances`)."""
        n, s_count = origins.shape[:2]
        best = np.full((n, s_count), np.inf)
        floor = self.floor[scene]
        oz, dz = origins[:, :, 2], dirs[:, :, 2]
        down = dz < 0.0
        plane = np.where(oz <= 0.0, 0.0, np.where(down, oz / np.where(down, -dz, 1.0), np.inf))
        best = np.where(floor[:, None], np.minimum(best, plane), best)
        bx = self.boxes
        for sc, rows in scene_groups(scene):
            o, d = origins[rows], dirs[rows]
            for j in range(bx.n_boxes):
                if bx.index[sc, j] < 0:
                    continue
                rot = bx.rotation[sc, j]
                lo = (o - bx.center[sc, j]) @ rot  # (m, S, 3) in the box frame
                ld = d @ rot
                parallel = np.abs(ld) < 1e-15
                safe = np.where(parallel, 1.0, ld)
                dist = slab_distances(lo, parallel, safe, bx.half[sc, j])
                best[rows] = np.minimum(best[rows], dist)
            if self._has_mesh[sc]:
                flat_o, flat_d = o.reshape(-1, 3), d.reshape(-1, 3)
                for _, obstacle in bx.meshes[sc]:
                    dist = mesh_distances(flat_o, flat_d, obstacle, reach_m).reshape(o.shape[:2])
                    best[rows] = np.minimum(best[rows], dist)
        return best

    def read_cm(
        self,
        rotation: FloatArray,
        translation: FloatArray,
        half_axis: FloatArray,
        scene: IntArray,
    ) -> FloatArray:
        """Noise-free readings [cm], (n, S); exactly the range when nothing is near."""
        origins, dirs = self.rays(rotation, translation, half_axis)
        dist = self.distances_m(origins, dirs, scene, self.range_m)
        return np.minimum(dist * 100.0, self.range_cm)


@dataclass(frozen=True, eq=False)
class NoiseStream:
    """The sensor noise a batch of trials continues: trial ``i`` reads the noise stream of a
    trial with its target and scene that started at ``start_q[i]`` and allows ``moves[i]``
    moves, from that trial's observation ``offset[i]`` on.

    Why: a secondary stage continues its primary's trial. :class:`~oscar_kit.controller.
    TwoStageController` runs both stages in one trial of both budgets, whose noise the
    secondary reads on after the primary's moves; the batched secondary stage (a trial of its
    own, from where the primary ended) reads the same noise so (:func:`~oscar_kit.rollout.
    run_secondary`).

    Attributes:
        start_q: Start of the trial each one continues [rad], (B, nq).
        offset: Observations of that trial read before this one starts, (B,).
        moves: The move budget of that trial, (B,): its stream holds ``moves + 1``
            observations.

    Raises:
        InvalidArgument: The shapes disagree, or an offset is negative or past the stream.
    """

    start_q: FloatArray
    offset: npt.NDArray[np.int64]
    moves: npt.NDArray[np.int64]

    def __post_init__(self) -> None:
        start_q = np.asarray(self.start_q, dtype=np.float64)
        offset = np.asarray(self.offset, dtype=np.int64)
        moves = np.asarray(self.moves, dtype=np.int64)
        b = len(offset)
        if offset.shape != (b,) or moves.shape != (b,) or start_q.ndim != 2 or len(start_q) != b:
            raise InvalidArgument(
                f"a noise stream needs start_q (B, nq), offset (B,) and moves (B,); got "
                f"{start_q.shape}, {offset.shape} and {moves.shape}"
            )
        if np.any(offset < 0) or np.any(offset > moves):
            raise InvalidArgument("a noise stream's offsets must lie in [0, moves]")
        object.__setattr__(self, "start_q", start_q)
        object.__setattr__(self, "offset", offset)
        object.__setattr__(self, "moves", moves)

    def __len__(self) -> int:
        return len(self.offset)

    @classmethod
    def own(cls, start_q: FloatArray, moves: int) -> NoiseStream:
        """Trials reading their own noise, of a trial of ``moves`` moves, from its start."""
        n = len(start_q)
        return cls(start_q, np.zeros(n, np.int64), np.full(n, moves, np.int64))

    def take(self, idx: npt.ArrayLike) -> NoiseStream:
        """The streams of trials ``idx`` (integer indices)."""
        rows = np.asarray(idx, dtype=np.int64)
        return NoiseStream(self.start_q[rows], self.offset[rows], self.moves[rows])

    def advanced(self, moves: npt.ArrayLike) -> NoiseStream:
        """The same streams, ``moves`` (B,) observations on: where trials that made those
        moves leave them."""
        return NoiseStream(self.start_q, self.offset + np.asarray(moves, np.int64), self.moves)

    @classmethod
    def concatenate(cls, streams: Sequence[NoiseStream]) -> NoiseStream:
        """One stream of all of ``streams``, in order."""
        return cls(
            np.concatenate([s.start_q for s in streams]),
            np.concatenate([s.offset for s in streams]),
            np.concatenate([s.moves for s in streams]),
        )


@dataclass(frozen=True)
class TrialNoise:
    """The noise of a batch of trials' readings, drawn when they start: trial ``i``'s
    observation after ``m`` moves gets ``noise_cm[i, m]`` and reads the range where
    ``missed[i, m]`` (:meth:`apply`).

    Attributes:
        noise_cm: Gaussian noise of every reading [cm], (B, reads, S).
        missed: Which readings are missed, (B, reads, S).
        when_clear: Whether a clear reading (the range) gets its noise too (the layout's
            ``noise_when_clear``).
    """

    noise_cm: FloatArray
    missed: npt.NDArray[np.bool_]
    when_clear: bool = True

    @classmethod
    def draw(
        cls,
        layout: SensorLayout,
        keys: Sequence[Sequence[int]],
        reads: int,
        stream: NoiseStream | None = None,
    ) -> TrialNoise:
        """The noise of ``reads`` observations of each trial, from its own stream: the
        generator seeded by its key (:func:`trial_noise_keys`) draws its Gaussian noise, all
        observations at once, then its dropouts. So a trial's noise does not depend on the
        other trials of its batch, nor on how many moves it makes.

        With a ``stream`` (trials that continue others, :class:`NoiseStream`), trial ``i``'s
        generator draws the ``stream.moves[i] + 1`` observations of the trial it continues
        and keeps ``reads`` of them from observation ``stream.offset[i]`` on.

        Raises:
            InvalidArgument: A continued stream has fewer than ``reads`` observations left.
        """
        width = layout.n_sensors
        noise = np.zeros((len(keys), reads, width))
        missed = np.zeros((len(keys), reads, width), dtype=np.bool_)
        if stream is not None and len(stream) != len(keys):
            raise InvalidArgument(f"{len(keys)} trials, but a noise stream of {len(stream)}")
        for i, key in enumerate(keys):
            rng = np.random.default_rng(list(key))
            first, total = 0, reads
            if stream is not None:
                first, total = int(stream.offset[i]), int(stream.moves[i]) + 1
                if first + reads > total:
                    raise InvalidArgument(
                        f"trial {i} continues a noise stream of {total} observations from "
                        f"observation {first}: {reads} more do not fit (a secondary stage "
                        "reads the rest of its pair's trial, both stages' moves)"
                    )
            if layout.noise_cm:
                noise[i] = rng.normal(0.0, layout.noise_cm, size=(total, width))[first:][:reads]
            if layout.dropout:
                missed[i] = (rng.random((total, width)) < layout.dropout)[first:][:reads]
        return cls(noise, missed, layout.noise_when_clear)

    def rows(self, rows: IntArray) -> TrialNoise:
        """The noise of the trials ``rows`` (copies)."""
        return TrialNoise(self.noise_cm[rows], self.missed[rows], self.when_clear)

    def renew(self, rows: IntArray, other: TrialNoise) -> None:
        """Give the trials in ``rows`` the noise of ``other`` (new trials in those slots)."""
        self.noise_cm[rows] = other.noise_cm
        self.missed[rows] = other.missed

    def apply(
        self, layout: SensorLayout, readings_cm: FloatArray, rows: IntArray, moves: IntArray
    ) -> FloatArray:
        """Readings [cm] (n, S) of trials ``rows`` after ``moves`` moves, with their noise
        (clipped to [0, range]; not on clear readings unless :attr:`when_clear`) and dropouts
        (the range)."""
        at = (np.asarray(rows), np.asarray(moves))
        noisy = np.clip(readings_cm + self.noise_cm[at], 0.0, layout.range_cm)
        if not self.when_clear:
            noisy = np.where(readings_cm >= layout.range_cm, layout.range_cm, noisy)
        return np.where(self.missed[at], layout.range_cm, noisy)


__all__ = [
    "ACROSS_FOUR",
    "ARM_CAMERA_LAYOUT",
    "ARM_LAYOUT",
    "BIAS_INPUT",
    "LAYOUTS",
    "N_JOINT_INPUTS",
    "PAPER_20CM_LAYOUT",
    "PAPER_LAYOUT",
    "WORLD_SIX",
    "LayoutSensors",
    "NoiseStream",
    "SensorLayout",
    "SensorSite",
    "TrialNoise",
    "get_layout",
    "trial_noise_keys",
]
