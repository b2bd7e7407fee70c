"""ffplan.planner.ocp.transcription: the NLP's index maps, pack / unpack, bounds from the terms,
the equality mask and the nlpsol options."""
from __future__ import annotations

import casadi as ca
import numpy as np

from ffplan.planner.ocp import gauss
from ffplan.planner.ocp.blocks import get_blocks
from ffplan.planner.ocp.limit_terms import TORQUE_HEADROOM
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.problem.loading import load_problem


def test_pack_unpack_and_bounds():
    pr = load_problem("planar3-time")
    ocp = build_ocp(pr, sigma=False)
    tr = gauss.transcribe(ocp.structure, get_blocks(ocp.robot))
    N, n = ocp.structure.N, ocp.robot.n
    assert tr.idx["q"].shape == (N + 1, n) and tr.idx["u"].shape == (N, n)
    assert tr.idx["T"].shape == (1,)
    allidx = np.concatenate([v.ravel() for v in tr.idx.values()])
    assert np.array_equal(np.sort(allidx), np.arange(tr.nx))     # a partition of x
    x = np.arange(tr.nx, dtype=float)
    sol = tr.unpack(x)
    assert np.array_equal(tr.pack(sol), x)
    lbx, ubx, lbg, ubg = tr.bounds(ocp)
    iq, iqd = tr.idx["q"], tr.idx["qd"]
    assert np.allclose(lbx[iq[0]], pr.start.q) and np.allclose(ubx[iq[0]], pr.start.q)
    assert np.all(lbx[iqd[0]] == 0) and np.all(ubx[iqd[-1]] == 0)
    assert np.allclose(ubx[iqd[5]], pr.limits.rate)
    assert lbx[tr.idx["T"]][0] == ocp.T_bounds[0] and ubx[tr.idx["T"]][0] == pr.horizon.max_duration
    it = tr.gidx["torque"]
    cap = 5.0 * (1 - TORQUE_HEADROOM)           # planar3-time's 5 N m, less the OCP's headroom
    assert np.allclose(ubg[it], cap) and np.allclose(lbg[it], -cap)
    assert len(lbg) == tr.ng and len(lbx) == tr.nx


def _transcribe(name, **kw):
    ocp = build_ocp(load_problem(name), sigma=kw.pop("sigma", False), **kw)
    return ocp, gauss.transcribe(ocp.structure, get_blocks(ocp.robot))


def test_inequality_groups_and_their_bounds():
    ocp, tr = _transcribe("planar3-edm")
    lbx, ubx, lbg, ubg = tr.bounds(ocp)
    eq = np.array(tr.equality_mask())
    f = tr.gidx["fuel"]
    assert not eq[f].any() and np.all(lbg[f] == 0) and np.all(np.isinf(ubg[f]))
    assert np.all(lbx[tr.idx["s"]] == 0) and np.all(np.isinf(ubx[tr.idx["s"]]))
    for grp in ("dyn_q", "dyn_qd", "goal_ee"):
        assert eq[tr.gidx[grp]].all() and np.all(lbg[tr.gidx[grp]] == ubg[tr.gidx[grp]])
    assert sorted(np.concatenate(list(tr.gidx.values()))) == list(range(tr.ng))   # a partition of g
    ocp, tr = _transcribe("planar3-obstacle")
    lbx, ubx, lbg, ubg = tr.bounds(ocp)
    ob = tr.gidx["obstacles"]
    assert np.all(lbg[ob] == 0) and np.all(np.isinf(ubg[ob]))
    assert not np.array(tr.equality_mask())[ob].any()


def test_objective_is_the_weighted_cost_terms():
    ocp, tr = _transcribe("planar3-time")
    assert tr.cost_names == ("effort", "rate", "attitude")
    rng = np.random.default_rng(5)
    x = rng.normal(scale=0.3, size=tr.nx)
    x[tr.idx["T"]] = 1.3
    p = np.array(ocp.p, dtype=float)
    w = dict(zip(("effort", "fuel", "attitude", "time", "rate"), rng.uniform(0.5, 2.0, 5)))
    p[ocp.layout["w"]] = [w[k] for k in ("effort", "fuel", "attitude", "time", "rate")]
    f = float(ca.Function("f", [tr.x, tr.p], [tr.f])(x, p))
    c = np.asarray(tr.cost_terms(x, p)).ravel()
    expect = sum(w[k] * c[i] for i, k in enumerate(tr.cost_names)) + w["time"] * 1.3
    assert abs(f - expect) < 1e-12 * max(1.0, abs(f))


def test_solver_options_follow_the_derivatives_choice():
    _, tr = _transcribe("planar3-reach")
    assert set(tr.solver_options()) == {"hess_lag", "jac_g", "grad_f"}
    tr.derivatives = {"hessian": "casadi", "jacobian": "interval"}
    assert set(tr.solver_options()) == {"jac_g", "grad_f"}
    tr.derivatives = {"hessian": "casadi", "jacobian": "casadi"}
    assert tr.solver_options() == {}


def test_carried_multipliers_keep_each_shared_groups_rows():
    ocp, tr = _transcribe("planar3-time", torque=False)
    ocp2, tr2 = _transcribe("planar3-time", torque=True)
    assert "torque" in tr2.gidx and "torque" not in tr.gidx and tr2.ng > tr.ng
    lam = np.random.default_rng(3).normal(size=tr.ng)
    out = tr2.carried_multipliers(tr, lam)
    assert out.shape == (tr2.ng,)
    for name, ii in tr.gidx.items():                       # every row of a shared group, by name
        assert np.array_equal(out[tr2.gidx[name]], lam[ii]), name
    assert np.all(out[tr2.gidx["torque"]] == 0)             # the new rows start at 0
    back = tr.carried_multipliers(tr2, out)                 # and back: the shared rows only
    assert np.array_equal(back, lam)
