"""oscar_kit: evolving obstacle avoidance for the OSCAR-6 robot arm.

A modern re-creation of Moriarty & Miikkulainen (1996), *Evolving Obstacle Avoidance Behavior in
a Robot Arm*: Pinocchio kinematics of a URDF arm, python-fcl collisions against trimesh
obstacles, six hand proximity sensors, the paper's reach task and Hierarchical SANE.
"""

from oscar_kit.budget import tutorial_budget
from oscar_kit.collision import (
    MODES,
    Clearance,
    CollisionChecker,
    CollisionReport,
    Contact,
    check_mode,
)
from oscar_kit.controller import Action, Controller, Observation
from oscar_kit.errors import OscarError
from oscar_kit.evaluation import Report, evaluate
from oscar_kit.ik import ElbowArmIK
from oscar_kit.network import ControllerNetwork
from oscar_kit.pretrained import load_pretrained, pretrained_names
from oscar_kit.reach.rules import ReachRules
from oscar_kit.robot import LinkShape, Oscar6, default_urdf_path
from oscar_kit.scene import (
    N_PAPER_PLACEMENTS,
    Obstacle,
    Placement,
    Scene,
    box,
    paper_placements,
    paper_scene,
    paper_scenes,
)
from oscar_kit.sensors import SENSOR_DIRECTIONS, SENSOR_NAMES, SENSOR_RANGE_M, ProximitySensors
from oscar_kit.targets import Targets, paper_targets
from oscar_kit.task import Episode, ReachTask

__version__ = "0.1.0"

__all__ = [
    "MODES",
    "N_PAPER_PLACEMENTS",
    "SENSOR_DIRECTIONS",
    "SENSOR_NAMES",
    "SENSOR_RANGE_M",
    "Action",
    "Clearance",
    "CollisionChecker",
    "CollisionReport",
    "Contact",
    "Controller",
    "ControllerNetwork",
    "ElbowArmIK",
    "Episode",
    "LinkShape",
    "Observation",
    "Obstacle",
    "Oscar6",
    "OscarError",
    "Placement",
    "ProximitySensors",
    "ReachRules",
    "ReachTask",
    "Report",
    "Scene",
    "Targets",
    "__version__",
    "box",
    "check_mode",
    "default_urdf_path",
    "evaluate",
    "load_pretrained",
    "paper_placements",
    "paper_scene",
    "paper_scenes",
    "paper_targets",
    "pretrained_names",
    "tutorial_budget",
]
