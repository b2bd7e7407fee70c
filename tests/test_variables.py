"""ffplan.planner.ocp.variables: sizes of the decision vector per structure, the index maps as a
partition of x, and the split into stages."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ffplan.planner.ocp.gauss import nodes_per_interval
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.ocp.variables import Variables
from ffplan.planner.problem.loading import load_problem


@pytest.mark.parametrize("name,kw", [("planar3-reach", {}), ("planar3-time", {}),
                                     ("planar3-edm", {}), ("spatial7-reach", {}),
                                     ("planar3-reach", {"base_rate": "algebraic"}),
                                     ("planar3-reach", {"base_rate": "explicit", "node_vars": True})])
def test_index_maps_partition_x_and_split_agrees(name, kw):
    s = build_ocp(load_problem(name), sigma=False, **kw).structure
    v = Variables.of(s, nodes_per_interval(s))
    idx = v.index_maps()
    allidx = np.concatenate([a.ravel() for a in idx.values()])
    assert np.array_equal(np.sort(allidx), np.arange(v.nx))
    assert idx["q"].shape == (s.N + 1, s.n) and idx["u"].shape == (s.N, s.n)
    assert idx["T"].size == (1 if s.free_time else 0)
    x = np.arange(v.nx, dtype=float)
    XK, UK = (np.asarray(ca.evalf(a)) for a in v.split(ca.DM(x)))
    assert np.array_equal(XK[:s.n, :].T, idx["q"]) and np.array_equal(UK[:s.n, :].T, idx["u"])
    gi, zf = v.z_map()
    assert gi.shape[1] == 2 * v.nxs + v.nus + (1 if s.free_time else 0)
    assert np.array_equal(gi[3, :s.n], idx["q"][3])
    assert np.array_equal(gi[3, v.nxs:v.nxs + s.n], idx["q"][4])
    assert zf[-1] == (1.0 / s.N if s.free_time else 1.0)


def test_sizes_follow_the_base_rate():
    pr = load_problem("planar3-reach")
    M = 3
    for kw, nvb, nnd in (({}, 0, 0), ({"base_rate": "algebraic"}, 3 * M, 0),
                         ({"base_rate": "explicit"}, M, 0), ({"node_vars": True}, 0, 6 * M)):
        s = build_ocp(pr, sigma=False, **kw).structure
        v = Variables.of(s, nodes_per_interval(s))
        assert (v.nvb, v.nnd, v.ns, v.A) == (nvb, nnd, 0, 1)
    e = build_ocp(load_problem("planar3-edm"), sigma=False).structure
    v = Variables.of(e, nodes_per_interval(e))
    assert (v.A, v.M, v.ns) == (0, 0, e.nodes * e.nb)
