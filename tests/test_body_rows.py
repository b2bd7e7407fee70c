"""ffplan.planner.planning.body_rows: the arm-body rows of the NLP (CasADi, the twin, each
interval with its own planes) equal the numpy model's ``n . e - w`` at the same points, and the
planes chosen at a point make its rows exactly its clearance less the margin (so a start that
keeps the margin is feasible)."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ffplan.planner.model.body import body_segment_distances, body_segment_ends
from ffplan.planner.ocp import gauss
from ffplan.planner.ocp.blocks import get_blocks
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.planning.body_rows import row_joints, set_body_planes
from ffplan.planner.problem.loading import load_problem

MARGIN_M = 0.05
TOL_ROWS_M = 1e-9          # the NLP's rows vs numpy at the same points (twin vs pinocchio FK) [m]
OUTSIDE_M = 1e-6           # a segment this far from the box has a closest-point plane [m] (TOUCH_M)


def _nlp_point(tr, ocp, seed: int) -> np.ndarray:
    """A seeded NLP point: joints inside the limits, small rates and accelerations."""
    rng = np.random.default_rng(seed)
    x = np.zeros(tr.nx)
    robot = ocp.robot
    idx = tr.idx
    x[idx["q"]] = np.array([robot.random_q(rng) for _ in range(ocp.structure.N + 1)])
    x[idx["qd"]] = rng.normal(scale=0.2, size=idx["qd"].shape)
    x[idx["u"]] = rng.normal(scale=0.5, size=idx["u"].shape)
    if idx["T"].size:
        x[idx["T"]] = 2.0
    return x


@pytest.mark.parametrize("name", ["planar3-edm", "spatial7-reach"])
def test_the_rows_are_the_numpy_gaps_beyond_each_intervals_planes(name):
    ocp = build_ocp(load_problem(name, {"limits": {"body_clearance_m": MARGIN_M}}), body=True)
    tr = gauss.transcribe(ocp.structure, get_blocks(ocp.robot))
    x = _nlp_point(tr, ocp, 5)
    sol = tr.unpack(x)
    set_body_planes(ocp, sol)
    planes = ocp.p[ocp.layout["planes"]].reshape(ocp.structure.N, -1, ocp.structure.body, 4)
    assert np.isfinite(planes).all()
    E = body_segment_ends(ocp.robot, row_joints(ocp, sol))                      # (N, P, S, 2, 3)
    want = np.einsum("kpsi,kpsei->kpse", planes[..., :3], E) - planes[..., 3][..., None]
    g = _g(tr, x, ocp.p)
    got = g[tr.gidx["body"]].reshape(want.shape)
    assert np.abs(got - want).max() <= TOL_ROWS_M
    # at the point the planes were chosen from: the least row of a segment is its distance less the margin
    D = body_segment_distances(ocp.robot, row_joints(ocp, sol).reshape(-1, ocp.robot.n)).reshape(want.shape[:3])
    out = D > OUTSIDE_M
    assert out.sum() > D.size // 2
    np.testing.assert_allclose(got.min(axis=-1)[out], D[out] - MARGIN_M, atol=TOL_ROWS_M)
    assert np.all(got.min(axis=-1)[~out] < -MARGIN_M + TOL_ROWS_M)      # inside: negative beyond the margin


def _g(tr, x, p) -> np.ndarray:
    return np.asarray(ca.Function("g", [tr.x, tr.p], [tr.g])(x, p)).ravel()


def test_the_planes_are_unset_until_a_solve_chooses_them():
    """Before :func:`set_body_planes` the planes are NaN, so rows that were never chosen cannot
    pass for satisfied."""
    ocp = build_ocp(load_problem("planar3-edm", {"limits": {"body_clearance_m": MARGIN_M}}), body=True)
    assert np.isnan(ocp.p[ocp.layout["planes"]]).all()
    assert not build_ocp(load_problem("planar3-edm")).structure.body
