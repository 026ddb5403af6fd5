"""Rollout back-ends: many reach-task trials at once, one by one, in lock-step or on workers.

Every back-end implements :class:`RolloutBackend` (network weight matrices, a
:class:`TrialBatch` and the trial rules in, a :class:`BatchResult` out) and returns the same
results, trial by trial: each runs the one move loop of :mod:`oscar_kit.reach.engine`.
:class:`BatchedBackend` is the fast one; :func:`run_secondary` runs the secondary stage of
design §6 on any of them.

The batched world (kinematics, contacts, sensors, the move rule) lives in :mod:`oscar_kit.world`
and the benchmark workloads in :mod:`oscar_kit.bench.workloads`; their names are still
importable from here, with a :class:`DeprecationWarning`.
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any

from oscar_kit.rollout.base import (
    CODE_COLLISION,
    CODE_ILLEGAL,
    CODE_MAX_MOVES,
    CODE_STOPPED,
    BatchResult,
    RolloutBackend,
    RunSettings,
    TrialBatch,
    check_networks,
)
from oscar_kit.rollout.batched import BatchedBackend
from oscar_kit.rollout.parallel import ProcessBackend, RayBackend, WorkerSpec
from oscar_kit.rollout.registry import BACKENDS, make_backend
from oscar_kit.rollout.secondary import SecondaryResult, handoff, run_secondary
from oscar_kit.rollout.serial import MatrixController, SerialBackend

#: Names that moved to :mod:`oscar_kit.world`, and their new modules.
_MOVED = {
    "BatchContacts": "oscar_kit.world.contacts",
    "BodyPoses": "oscar_kit.world.contacts",
    "ChainKinematics": "oscar_kit.world.kinematics",
    "Pose": "oscar_kit.world.kinematics",
    "MoveChecker": "oscar_kit.world.motion",
    "BatchSensors": "oscar_kit.world.sensors",
    "moving_networks": "oscar_kit.bench.workloads",
    "protocol_batch": "oscar_kit.bench.workloads",
    "random_networks": "oscar_kit.bench.workloads",
}


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        warnings.warn(
            f"oscar_kit.rollout.{name} moved to {_MOVED[name]}.{name}; import it from there",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module 'oscar_kit.rollout' has no attribute {name!r}")


__all__ = [
    "BACKENDS",
    "CODE_COLLISION",
    "CODE_ILLEGAL",
    "CODE_MAX_MOVES",
    "CODE_STOPPED",
    "BatchResult",
    "BatchedBackend",
    "MatrixController",
    "ProcessBackend",
    "RayBackend",
    "RolloutBackend",
    "RunSettings",
    "SecondaryResult",
    "SerialBackend",
    "TrialBatch",
    "WorkerSpec",
    "check_networks",
    "handoff",
    "make_backend",
    "run_secondary",
]
