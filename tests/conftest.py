"""Shared fixtures: one robot per session and seeded generators."""

from __future__ import annotations

import numpy as np
import pytest

import oscar_kit as ok


@pytest.fixture(scope="session")
def robot() -> ok.Oscar6:
    return ok.Oscar6()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


def random_configurations(
    robot: ok.Oscar6, rng: np.random.Generator, n: int, all_joints: bool = True
) -> np.ndarray:
    """``n`` configurations uniform within the joint limits (joints 4-6 zero unless all_joints)."""
    q = rng.uniform(robot.lower, robot.upper, size=(n, robot.nq))
    if not all_joints:
        q[:, 3:] = 0.0
    return q
