"""The paper's target set: 450 hand positions, 400 for training and 50 for testing (design §5).

Targets are drawn by a seeded procedure in the reach space of van der Smagt (1995) as used by
Moriarty & Miikkulainen (1996), "targets placed within a 180 degree rotation of the first
joint": joint 1 within ±90°, joints 2 and 3 uniform within their limits, joints 4-6 at 0; a draw
is kept when the hand is between 0.06 m (exclusive) and 1.0 m above the floor, at least 0.30 m
from the base axis, inside that 180° sector (azimuth within ±90° of world +x: with the shoulder
pitched backwards, joint 1 at ±90° alone would put the hand anywhere around the base), and
the configuration that reaches it is legal for the whole arm (no link below the floor, no
self-collision), so every target is reachable. Start configurations use the same reach space
(``ReachTask.sample_start``). The result is shipped in
``oscar_kit/data/targets.npz`` and a test regenerates it bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources

import numpy as np
import numpy.typing as npt

from oscar_kit.collision import CollisionChecker
from oscar_kit.errors import FileFormatError, InvalidArgument
from oscar_kit.robot import Oscar6
from oscar_kit.scene import Scene

FloatArray = npt.NDArray[np.float64]

TARGET_SEED = 1996
N_TARGETS = 450
N_TRAIN = 400
#: Joint-1 range of the reach space [rad] (±90°); also the hand's azimuth range about +x.
REACH_JOINT1_RAD = math.radians(90.0)
MIN_HEIGHT_M = 0.06
MAX_HEIGHT_M = 1.0
MIN_RADIUS_M = 0.30
TARGETS_FILE = "targets.npz"
_FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class Targets:
    """A target set.

    Attributes:
        positions: All target positions in the world frame [m], shape (n, 3).
        joints: The joint-1..3 values [rad] that reach each target, shape (n, 3).
        n_train: The first ``n_train`` targets are the training set, the rest the test set.
        seed: Seed of the procedure that drew them.
    """

    positions: FloatArray
    joints: FloatArray
    n_train: int
    seed: int

    @property
    def train(self) -> FloatArray:
        """Training targets [m], shape (n_train, 3)."""
        return self.positions[: self.n_train]

    @property
    def test(self) -> FloatArray:
        """Test targets [m], shape (n - n_train, 3)."""
        return self.positions[self.n_train :]


#: Farthest a target may be from the base [m]: the arm reaches 1.2 m; beyond a kilometre the
#: squared distances of the obstacle and score computations would overflow for no purpose.
MAX_TARGET_DISTANCE_M = 1000.0


def check_targets(targets: npt.NDArray[np.float64], label: str = "target") -> None:
    """Raise :class:`InvalidArgument` unless every target (..., 3) [m] is finite and within
    :data:`MAX_TARGET_DISTANCE_M` of the base on every axis."""
    arr = np.asarray(targets, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise InvalidArgument(f"{label} must be finite [m], got {arr.tolist()}")
    if np.any(np.abs(arr) > MAX_TARGET_DISTANCE_M):
        raise InvalidArgument(
            f"{label} must lie within {MAX_TARGET_DISTANCE_M:g} m of the base on every axis "
            f"(the arm reaches about 1.2 m), got {arr.tolist()}"
        )


def in_reach_space(hand: FloatArray) -> bool:
    """Whether a hand position [m] satisfies the height, radius and 180° sector rules."""
    radius = math.hypot(hand[0], hand[1])
    azimuth = math.atan2(hand[1], hand[0])
    return bool(
        MIN_HEIGHT_M < hand[2] <= MAX_HEIGHT_M
        and radius >= MIN_RADIUS_M
        and abs(azimuth) <= REACH_JOINT1_RAD
    )


def maybe_in_reach_space(hands: FloatArray, slack: float = 1e-9) -> npt.NDArray[np.bool_]:
    """A vectorised screen for :func:`in_reach_space` over hand positions (n, 3) [m].

    Every bound is widened by ``slack`` (metres, and radians for the sector), so no position
    the exact test accepts is screened out, whatever the rounding of the kinematics that
    produced ``hands``; survivors still need the exact test.
    """
    radius = np.hypot(hands[:, 0], hands[:, 1])
    azimuth = np.arctan2(hands[:, 1], hands[:, 0])
    return (
        (hands[:, 2] > MIN_HEIGHT_M - slack)
        & (hands[:, 2] <= MAX_HEIGHT_M + slack)
        & (radius >= MIN_RADIUS_M - slack)
        & (np.abs(azimuth) <= REACH_JOINT1_RAD + slack)
    )


def generate_targets(
    robot: Oscar6 | None = None,
    n: int = N_TARGETS,
    seed: int = TARGET_SEED,
    n_train: int = N_TRAIN,
) -> Targets:
    """Draw ``n`` targets with the procedure of the module docstring."""
    if not 0 <= n_train <= n:
        raise InvalidArgument(f"n_train must be in 0..n ({n}), got {n_train}")
    robot = Oscar6() if robot is None else robot
    rng = np.random.default_rng(seed)
    free_space = CollisionChecker(robot, Scene([], floor=True), mode="full_arm")
    idx = list(robot.controlled)
    low = robot.lower[idx].copy()
    high = robot.upper[idx].copy()
    low[0], high[0] = -REACH_JOINT1_RAD, REACH_JOINT1_RAD
    positions: list[FloatArray] = []
    joints: list[FloatArray] = []
    while len(positions) < n:
        q3 = rng.uniform(low, high)
        q = robot.full_q(q3)
        hand = robot.hand_position(q)
        if in_reach_space(hand) and not free_space.in_collision(q):
            positions.append(hand)
            joints.append(q3)
    return Targets(np.array(positions), np.array(joints), n_train, seed)


def save_targets(targets: Targets, path: str) -> None:
    """Write a target set as ``.npz`` (no pickles)."""
    np.savez(
        path,
        positions=targets.positions,
        joints=targets.joints,
        n_train=np.int64(targets.n_train),
        seed=np.int64(targets.seed),
        version=np.int64(_FORMAT_VERSION),
    )


def load_targets(path: str) -> Targets:
    """Read a target set written by :func:`save_targets`."""
    with np.load(path, allow_pickle=False) as data:
        missing = {"positions", "joints", "n_train", "seed", "version"} - set(data.files)
        if missing:
            raise FileFormatError(f"target file {path!r} lacks {sorted(missing)}")
        return Targets(
            np.array(data["positions"]),
            np.array(data["joints"]),
            int(data["n_train"]),
            int(data["seed"]),
        )


def paper_targets() -> Targets:
    """The shipped 450 targets (400 train, 50 test) [m]."""
    with resources.as_file(resources.files("oscar_kit").joinpath("data", TARGETS_FILE)) as path:
        return load_targets(str(path))


__all__ = [
    "MAX_HEIGHT_M",
    "MAX_TARGET_DISTANCE_M",
    "MIN_HEIGHT_M",
    "MIN_RADIUS_M",
    "N_TARGETS",
    "N_TRAIN",
    "REACH_JOINT1_RAD",
    "TARGET_SEED",
    "Targets",
    "check_targets",
    "generate_targets",
    "in_reach_space",
    "load_targets",
    "maybe_in_reach_space",
    "paper_targets",
    "save_targets",
]
