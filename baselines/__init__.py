"""Baseline controllers for the OSCAR-6 reach task.

``BASELINES`` maps each baseline's CLI name to a factory taking the robot.
"""

from __future__ import annotations

from collections.abc import Callable

from baselines.camera_linear import CameraLinearController
from baselines.dls import DLSController
from baselines.joint_path import JointPathController
from oscar_kit.controller import Controller
from oscar_kit.errors import UnknownName
from oscar_kit.robot import Oscar6

BASELINES: dict[str, Callable[[Oscar6], Controller]] = {
    "dls": lambda robot: DLSController(robot),
    "joint-path": lambda robot: JointPathController(robot),
    "camera-linear": lambda robot: CameraLinearController(robot),
    "planner": lambda robot: _planner(robot),
}


def _planner(robot: Oscar6) -> Controller:
    from baselines.planner import PlannerController  # needs OMPL: imported when asked for

    return PlannerController(robot)


def make_baseline(name: str, robot: Oscar6) -> Controller:
    """Build the baseline called ``name``; raises :class:`UnknownName` listing the valid ones."""
    if name not in BASELINES:
        raise UnknownName("baseline", name, sorted(BASELINES))
    return BASELINES[name](robot)


__all__ = [
    "BASELINES",
    "CameraLinearController",
    "DLSController",
    "JointPathController",
    "make_baseline",
]
