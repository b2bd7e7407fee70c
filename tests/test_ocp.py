"""ffplan.planner.ocp.structure: the structure, the time horizon and the parameters of a request."""
from __future__ import annotations

import math

import numpy as np

from ffplan.planner.costs import WEIGHT_KEYS
from ffplan.planner.ocp.structure import (
    OCPStructure,
    TimeHorizon,
    build_ocp,
    param_layout,
    structure_of,
)
from ffplan.planner.problem.loading import load_problem


def test_structure_from_problems():
    s = build_ocp(load_problem("planar3-reach")).structure
    assert s.free_floating and s.attitude_goal and s.att_dim == 1 and not s.fuel and not s.torque
    assert s.sigma == (load_problem("planar3-reach").solver.sigma_margin > 0)
    e = build_ocp(load_problem("planar3-edm")).structure
    assert not e.free_floating and e.fuel and e.att_dim == 0
    t = build_ocp(load_problem("planar3-time")).structure
    assert t.free_time and t.torque
    o = build_ocp(load_problem("planar3-obstacle")).structure
    assert o.obstacles == ("sphere",)
    sp = build_ocp(load_problem("spatial7-reach")).structure
    assert sp.att_dim == 4 and sp.attitude_goal and sp.substeps >= 1
    assert sp.body and not build_ocp(load_problem("spatial7-reach"), body=False).structure.body   # default margin
    # lazy margin: the api asks for the structure without the constraint first
    assert build_ocp(load_problem("planar3-reach"), sigma=False).structure.sigma is False


def test_same_shape_same_structure_other_numbers():
    a = build_ocp(load_problem("planar3-reach", {"horizon": {"duration": 2.0}}))
    b = build_ocp(load_problem("planar3-reach", {"goal": {"ee_position": [0.40, 0.30]},
                                                 "horizon": {"duration": 2.5}}))
    assert a.structure == b.structure and hash(a.structure) == hash(b.structure)
    assert isinstance(a.structure, OCPStructure)
    assert not np.allclose(a.p, b.p)
    lay = a.layout
    assert np.allclose(b.p[lay["goal"]], [0.40, 0.30]) and b.p[lay["T"]][0] == 2.5
    c = build_ocp(load_problem("planar3-reach", {"horizon": {"intervals": 12}}))
    assert c.structure != a.structure


def test_parameter_layout_and_weights():
    pr = load_problem("planar3-time")
    o = build_ocp(pr)
    lay = param_layout(o.structure)
    assert lay["_size"].stop == len(o.p)
    w = o.p[lay["w"]]
    assert len(w) == len(WEIGHT_KEYS)
    assert w[WEIGHT_KEYS.index("time")] == 1.0
    assert w[WEIGHT_KEYS.index("effort")] == pr.objective.weights["effort"]
    assert np.allclose(o.p[lay["c0"]], pr.start_com())
    assert o.T_bounds[0] > 0 and o.T_bounds[1] == pr.horizon.max_duration


def test_time_horizon_fixed_and_free():
    fixed = build_ocp(load_problem("planar3-reach", {"horizon": {"duration": 2.0}}), sigma=False)
    T = 2.0
    assert not fixed.time.free and fixed.time.bounds == (T, T) and fixed.time.n_vars == 0
    pr = load_problem("planar3-time")
    free = build_ocp(pr, sigma=False)
    assert free.time.free and free.time.n_vars == 1 and free.time.N == free.structure.N
    assert free.T_bounds == free.time.bounds
    assert free.time.lower > 0 and free.time.upper == pr.horizon.max_duration
    # the structure's horizon has the shape, not the numbers (it is a cache key's part)
    st = free.structure.time
    assert st.free and st.N == free.structure.N and math.isnan(st.duration)
    # a duration range is a free final time in its bounds, its guess the initial T
    rng = build_ocp(load_problem("planar3-reach"), sigma=False)
    hz = rng.problem.horizon
    assert rng.time.free and rng.time.bounds == (hz.min_duration, hz.max_duration) == (1.0, 8.0)
    assert rng.time.duration == hz.duration and 1.0 < hz.duration < 8.0
    x, p = np.arange(5.0), np.arange(3.0)
    assert TimeHorizon(N=4, free=True).final_time(x, p, {"T": slice(1, 2)}) == 4.0
    assert TimeHorizon(N=4, free=False).final_time(x, p, {"T": slice(1, 2)})[0] == 1.0


def test_structure_of_is_build_ocps_structure():
    pr = load_problem("spatial7-reach")
    assert structure_of(pr, sigma=False) == build_ocp(pr, sigma=False).structure
    assert structure_of(pr, nodes=2, substeps=3).nodes == 2
    assert structure_of(pr, nodes=2, substeps=3).substeps == 3
