"""Shared fixtures: the shipped robots; a per-session on-disk PIW cache."""
from __future__ import annotations

import os

import pytest

from ffplan.planner.model.robot import get_robot, robot_catalog
from ffplan.planner.ocp import compiled

ROBOT_NAMES = sorted(robot_catalog())


@pytest.fixture(scope="session")
def robots():
    """All shipped robots by name: ``{"planar2": Robot, ...}``."""
    return {name: get_robot(name) for name in ROBOT_NAMES}


@pytest.fixture(params=ROBOT_NAMES)
def robot(request):
    """Each shipped robot in turn (parametrised)."""
    return get_robot(request.param)


@pytest.fixture(scope="session", autouse=True)
def _jit_off():
    """The suite evaluates derivatives with CasADi's VM (``FFPLAN_JIT=0``, whatever the shell
    exports; ``FFPLAN_TEST_JIT`` sets another mode): every structure would otherwise be
    compiled anew in the session's empty cache folder, in processes that outlive the tests;
    tests/test_compiled.py tests the default (``auto``) and the compiled path.  At the end, the
    background compiles this process started are stopped."""
    old = os.environ.get("FFPLAN_JIT")
    os.environ["FFPLAN_JIT"] = os.environ.get("FFPLAN_TEST_JIT", "0")
    yield
    compiled.stop_pending()
    if old is None:
        os.environ.pop("FFPLAN_JIT", None)
    else:
        os.environ["FFPLAN_JIT"] = old


@pytest.fixture(scope="session", autouse=True)
def _piw_cache_dir(tmp_path_factory):
    """Point the on-disk PIW cache (ffplan.planner.cache.cache_dir("piw")) at a folder of this session,
    so that no test reads or writes the user's ~/.cache/ffplan (subprocesses inherit it)."""
    old = os.environ.get("FFPLAN_CACHE_DIR")
    os.environ["FFPLAN_CACHE_DIR"] = str(tmp_path_factory.mktemp("ffplan-cache"))
    yield
    if old is None:
        os.environ.pop("FFPLAN_CACHE_DIR", None)
    else:
        os.environ["FFPLAN_CACHE_DIR"] = old
