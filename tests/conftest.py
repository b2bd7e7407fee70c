"""Shared fixtures: the shipped robots."""
from __future__ import annotations

import pytest

from planner.robot import get_robot, robot_catalog

ROBOT_NAMES = sorted(robot_catalog())


@pytest.fixture(scope="session")
def robots():
    """All shipped robots by name: ``{"planar2": Robot, ...}``."""
    return {name: get_robot(name) for name in ROBOT_NAMES}


@pytest.fixture(params=ROBOT_NAMES)
def robot(request):
    """Each shipped robot in turn (parametrised)."""
    return get_robot(request.param)
