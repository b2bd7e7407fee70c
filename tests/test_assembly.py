"""ffplan.planner.ocp.assembly: the NLP's Hessian of the Lagrangian, constraint Jacobian and
objective gradient assembled from per-interval blocks equal CasADi's own, entry by entry."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ffplan.planner.costs import WEIGHT_KEYS
from ffplan.planner.ocp import gauss
from ffplan.planner.ocp.blocks import get_blocks
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.problem.loading import load_problem

TOL_HESS = 1e-10           # interval-assembled Hessian vs CasADi's own (relative to max |H|)


BODY_MARGIN_M = 0.05       # limits.body_clearance_m of the cases with the arm-body rows


def _ocp(name, sigma):
    """The OCP of ``name`` with the margin rows (``sigma`` True, without the arm-body rows), the
    arm-body rows (``"body"``), or neither."""
    if sigma == "body":
        ocp = build_ocp(load_problem(name, {"limits": {"body_clearance_m": BODY_MARGIN_M}}), body=True)
        sl = ocp.layout["planes"]          # every interval's planes its own (seeded)
        ocp.p[sl] = np.random.default_rng(9).normal(size=sl.stop - sl.start)
        return ocp
    return build_ocp(load_problem(name), sigma=sigma, body=False)


@pytest.mark.parametrize("name,sigma", [("planar3-reach", False), ("planar3-time", False),
                                        ("planar3-edm", False), ("planar3-obstacle", False),
                                        ("spatial7-reach", False), ("spatial7-reach", True),
                                        ("planar3-edm", True), ("planar3-edm", "body"),
                                        ("spatial7-reach", "body")])
def test_interval_hessian_is_the_lagrangian_hessian(name, sigma):
    """The NLP's Hessian of the Lagrangian assembled from per-interval blocks (with the
    chain rule through the base rate at its nodes, the margin and the arm-body segment ends inside
    an interval) equals CasADi's MX Hessian of ``lam_f f + lam_g . g`` entry by entry at a random
    point, and has its sparsity."""
    ocp = _ocp(name, sigma)
    tr = gauss.transcribe(ocp.structure, get_blocks(ocp.robot))
    assert tr.solver_options().get("hess_lag") is tr.hess_lag
    lf, lg = ca.MX.sym("lf"), ca.MX.sym("lg", tr.ng)
    ref = ca.Function("ref", [tr.x, tr.p, lf, lg],
                      [ca.triu(ca.hessian(lf * tr.f + ca.dot(lg, tr.g), tr.x)[0])])
    rng = np.random.default_rng(7)
    x = rng.normal(scale=0.3, size=tr.nx)
    if tr.idx["T"].size:
        x[tr.idx["T"]] = 1.7
    lam = rng.normal(size=tr.ng)
    A = np.asarray(ca.DM(ref(x, ocp.p, 0.7, lam)).full())
    B = np.asarray(ca.DM(tr.hess_lag(x, ocp.p, 0.7, lam)).full())
    scale = np.abs(A).max()
    assert scale > 0
    assert np.abs(A - B).max() <= TOL_HESS * scale, np.abs(A - B).max()
    # no structural entry of the reference is missing
    assert ref.sparsity_out(0).is_subset(tr.hess_lag.sparsity_out(0))


@pytest.mark.parametrize("name,sigma", [("planar3-time", False), ("planar3-edm", False),
                                        ("planar3-obstacle", False), ("spatial7-reach", False),
                                        ("spatial7-reach", True), ("planar3-edm", True),
                                        ("planar3-edm", "body"), ("spatial7-reach", "body")])
def test_interval_jacobian_is_the_constraint_jacobian(name, sigma):
    """The constraint Jacobian assembled from per-interval blocks (with the chain rule through
    the closed values: the base rate, the margin and the arm-body segment ends inside an
    interval) equals
    CasADi's MX Jacobian of g (and its g the NLP's g) at a random point."""
    ocp = _ocp(name, sigma)
    tr = gauss.transcribe(ocp.structure, get_blocks(ocp.robot))
    assert tr.solver_options().get("jac_g") is tr.jac_g
    ref = ca.Function("ref", [tr.x, tr.p], [tr.g, ca.jacobian(tr.g, tr.x)])
    rng = np.random.default_rng(8)
    x = rng.normal(scale=0.3, size=tr.nx)
    if tr.idx["T"].size:
        x[tr.idx["T"]] = 1.7
    g1, A = ref(x, ocp.p)
    g2, B = tr.jac_g(x, ocp.p)
    assert np.abs(np.asarray(g1 - g2)).max() <= TOL_HESS
    A, B = ca.DM(A).full(), ca.DM(B).full()
    assert np.abs(A).max() > 0
    assert np.abs(A - B).max() <= TOL_HESS * np.abs(A).max()
    assert ref.sparsity_out(1).is_subset(tr.jac_g.sparsity_out(1))
    # the objective's gradient, with every cost weight non-zero
    assert tr.solver_options().get("grad_f") is tr.grad_f
    p = np.array(ocp.p, dtype=float)
    p[ocp.layout["w"]] = rng.uniform(0.5, 2.0, size=len(WEIGHT_KEYS))
    reff = ca.Function("reff", [tr.x, tr.p], [tr.f, ca.gradient(tr.f, tr.x)])
    f1, d1 = reff(x, p)
    f2, d2 = tr.grad_f(x, p)
    assert abs(float(f1 - f2)) <= TOL_HESS * max(1.0, abs(float(f1)))
    d1 = np.asarray(d1).ravel()
    assert np.abs(d1).max() > 0
    assert np.abs(d1 - np.asarray(d2).ravel()).max() <= TOL_HESS * np.abs(d1).max()
