"""OMPL for the seeds: RRTConnect in a box of R^d, and the seeding of OMPL's RNG.

OMPL (nanobind bindings) plans geometric paths for :mod:`ffplan.planner.planning.ompl_seed`
(end-effector positions in W) and :mod:`ffplan.planner.planning.reorientation_seed`
(joint space).  OMPL's planner runs until an exact solution is found or the time limit
passes, so a fixed RNG seed gives the same path.  Its log level is WARN.
"""
from __future__ import annotations

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

__all__ = ["set_ompl_seed", "rrt_connect"]

ou.setLogLevel(ou.LogLevel.LOG_WARN)


def set_ompl_seed(seed: int) -> int:
    """Seed OMPL's RNG (0 is not allowed by OMPL and becomes 1). Returns the seed used.

    OMPL logs an error when seeding after its first RNG was made; the seed still
    governs every RNG made afterwards (tests/test_seed.py checks repeatability), so
    that message is silenced.
    """
    s = int(seed) if int(seed) > 0 else 1
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    try:
        ou.RNG.setSeed(s)
    finally:
        ou.setLogLevel(ou.LogLevel.LOG_WARN)
    return s


def rrt_connect(dim: int, low, high, valid, start, goal, time_limit: float,
                range_frac: float = 0.05, resolution: float = 0.005,
                as_tuple: bool = False) -> np.ndarray | None:
    """Plan with RRTConnect in the box ``[low, high]`` of R^dim.

    Args:
        valid: ``valid(x) -> bool``, the state validity test; ``x`` an array of shape (dim,), or
            a tuple of ``dim`` floats with ``as_tuple`` (cheaper to build per check).
        start, goal: end states, shape (dim,).
        time_limit: OMPL's time limit [s].
        range_frac: the planner's range as a fraction of the box's largest side.
        resolution: validity-checking resolution along motions (a fraction of the space extent).

    Returns:
        The simplified path's waypoints, shape (K, dim), or None when no exact solution was found.
    """
    space = ob.RealVectorStateSpace(dim)
    b = ob.RealVectorBounds(dim)
    for i in range(dim):
        b.setLow(i, float(low[i]))
        b.setHigh(i, float(high[i]))
    space.setBounds(b)
    ss = og.SimpleSetup(space)
    idx = range(dim)
    if as_tuple and dim == 2:       # most queries: the plane; no generator per check
        ss.setStateValidityChecker(lambda s: bool(valid((s[0], s[1]))))
    elif as_tuple and dim == 3:
        ss.setStateValidityChecker(lambda s: bool(valid((s[0], s[1], s[2]))))
    elif as_tuple:
        ss.setStateValidityChecker(lambda s: bool(valid(tuple(s[i] for i in idx))))
    else:
        ss.setStateValidityChecker(lambda s: bool(valid(np.array([s[i] for i in idx]))))
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(resolution)
    st, gl = space.allocState(), space.allocState()
    for i in range(dim):
        st[i], gl[i] = float(start[i]), float(goal[i])
    ss.setStartAndGoalStates(st, gl)
    planner = og.RRTConnect(si)
    planner.setRange(range_frac * float(np.max(np.asarray(high) - np.asarray(low))))
    ss.setPlanner(planner)
    # A plain timed condition: ``solve(seconds)`` adds, from 1 s up, a thread that polls the
    # clock every 10 ms, and joining it costs about a millisecond a query (docs/benchmarks.md).
    ss.solve(ob.timedPlannerTerminationCondition(float(time_limit)))
    if not ss.haveExactSolutionPath():
        return None
    ss.simplifySolution()
    path = ss.getSolutionPath()
    return np.array([[s[i] for i in range(dim)] for s in path.getStates()])
