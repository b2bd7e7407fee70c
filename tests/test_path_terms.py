"""ffplan.planner.ocp.path_terms: the OCP's obstacle rows (ObstacleClearance) are the exact distance
of every whole link to the obstacle (coal on pinocchio placements), at the Gauss nodes and the end
knot of every interval, less the radius and the margin; the singularity-margin rows (SigmaMargin)
at the interval midpoints refuse a path that crosses a singular configuration between two knots
that keep the margin (against pinocchio's SVD of J*)."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from sigma_util import CROSSINGS, crossing_path

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.geometry import arm_segments
from ffplan.planner.ocp import gauss
from ffplan.planner.ocp.blocks import get_blocks
from ffplan.planner.ocp.path_terms import SIGMA_FRACTIONS, SMOOTH_M, SigmaMargin
from ffplan.planner.ocp.structure import OBSTACLE_MARGIN_M, build_ocp, param_layout
from ffplan.planner.ocp.variables import Variables
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.dense_check import segment_obstacle_distance

TOL_ROW_M = 1e-9      # row vs coal distance less radius and margin, beyond the smoothing [m]
SIGMA_GAP = 1e-3      # every test point's sigma_min is this far from the margin [m/rad]: the sign
                      # of the rows is then decided, not a rounding matter


def _tol(d) -> np.ndarray:
    """Allowed row error at distance ``d`` [m] from the smoothed point or box: the smoothing
    ``sqrt(d^2 + SMOOTH_M^2) - d <= SMOOTH_M^2 / 2d`` (at most SMOOTH_M) plus TOL_ROW_M."""
    d = np.asarray(d, dtype=float)
    return TOL_ROW_M + np.minimum(SMOOTH_M, SMOOTH_M ** 2 / (2 * np.maximum(d, 1e-300)))

OBSTACLES = {
    "sphere": {"type": "sphere", "center": [0.2, 0.9], "radius": 0.1},
    "box": {"type": "box", "center": [-0.3, 0.5], "half_extents": [0.08, 0.15]},
    "capsule": {"type": "capsule", "center": [0.1, 0.8], "half_axis": [0.12, -0.05], "radius": 0.06},
}


@pytest.mark.parametrize("kind", sorted(OBSTACLES))
def test_obstacle_rows_are_exact_link_distances(kind):
    problem = load_problem("planar3-obstacle", {"obstacles": [OBSTACLES[kind]]})
    ocp = build_ocp(problem, sigma=False)
    robot, s = ocp.robot, ocp.structure
    tr = gauss.transcribe(s, get_blocks(robot))
    ob = tr.gidx["obstacles"]
    rng = np.random.default_rng(3)
    x = np.zeros(tr.nx)
    for k in ("q", "qd", "u"):
        x[tr.idx[k]] = rng.uniform(-1.0, 1.0, tr.idx[k].shape) + (1.6 if k == "q" else 0.0)
    x[tr.idx["att"]] = rng.uniform(-0.3, 0.3, tr.idx["att"].shape)
    x[tr.idx["T"]] = problem.horizon.duration if tr.idx["T"].size else 0.0
    g = np.asarray(ca.Function("g", [tr.x, tr.p], [tr.g])(x, ocp.p)).ravel()[ob]
    sol = tr.unpack(x)
    N, T = s.N, problem.horizon.duration
    h = T / N
    fracs = list(gauss.gauss_legendre(s.nodes)[0]) + [1.0]
    o = problem.obstacles[0]
    radius = o.radius if o.type in ("sphere", "capsule") else 0.0
    c0 = ocp.c0
    rows = g.reshape(N, len(fracs), -1)
    seen_negative = seen_positive = False
    for k in range(N):
        for i, f in enumerate(fracs):
            q, _ = gauss.joint_path(sol["q"][k], sol["qd"][k], sol["u"][k], f * h)
            if f == 1.0:
                q = sol["q"][k + 1]          # the end knot's own joints (x need not be dynamic)
            th = (1 - f) * sol["att"][k, 0] + f * sol["att"][k + 1, 0]
            R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
            c_loc = robot.com(np.array([0.0, 0.0, 0.0]), q)[:2]     # CM in base axes, base at origin
            base = np.concatenate([c0[:2] - R @ c_loc, [th]])       # the CM stays at c0
            segs = arm_segments(robot, base, q)
            want = [segment_obstacle_distance(o, a, b) - OBSTACLE_MARGIN_M for a, b in segs]
            got, want = rows[k, i], np.array(want)
            d = want + OBSTACLE_MARGIN_M + radius       # distance to the centre / the axis / the box
            pos = d > 0 if kind == "box" else np.ones(len(d), dtype=bool)   # inside a box: flat
            assert np.all(np.abs(got - want)[pos] <= _tol(d[pos])), (k, i, got, want)
            seen_negative |= bool(np.any(got < 0))
            seen_positive |= bool(np.any(got > 0))
    assert seen_negative and seen_positive         # the random states exercise both sides


def _sigma_rows(problem):
    """``(F, structure, var)``: SigmaMargin's rows of one interval as a function of the interval
    function's inputs ``(x_k, x_k+1, u_k, h, p)``, on the OCP of ``problem`` with the margin
    (without the arm-body rows)."""
    ocp = build_ocp(problem, sigma=True, body=False)
    s = ocp.structure
    var = Variables.of(s, gauss.nodes_per_interval(s))
    ctx = gauss.Interval(s, get_blocks(ocp.robot), var, param_layout(s))
    rows = SigmaMargin().expr(ctx)
    o, _, values, _ = ctx.closed_form()                  # the midpoint rows' closed values
    return ca.Function("sigma_rows", list(ctx.args), [ca.substitute(rows, o, values)]), ocp, var


@pytest.mark.parametrize("name", sorted(CROSSINGS))
def test_sigma_rows_refuse_a_singular_crossing_between_the_knots(name):
    """A rest-to-rest path through the arm-straight (planar3) / elbow-straight (spatial7)
    configuration at the midpoint of one interval, every knot outside the margin: on every
    interval, at the midpoint and the end knot, the rows are all >= 0 exactly where pinocchio's
    sigma_min(J*) (SVD) keeps the margin, so the knot rows accept the path and the crossing
    interval's midpoint rows refuse it."""
    problem = load_problem(name)
    F, ocp, var = _sigma_rows(problem)
    robot, s, eps = ocp.robot, ocp.structure, problem.solver.sigma_margin
    n, N = robot.n, s.N
    h, k = problem.horizon.duration / N, N // 2
    _, q, qd, u = crossing_path(*CROSSINGS[name], N, k, h)
    u_rows = var.interval_slices()["u"]
    sig_at = {}
    for i in range(N):
        xk, xk1, uk = np.zeros(var.nxs), np.zeros(var.nxs), np.zeros(var.nus)
        xk[:2 * n], xk1[:2 * n], uk[u_rows] = np.r_[q[i], qd[i]], np.r_[q[i + 1], qd[i + 1]], u[i]
        rows = np.asarray(F(xk, xk1, uk, h, ocp.p)).reshape(len(SIGMA_FRACTIONS), -1)
        for j, f in enumerate(SIGMA_FRACTIONS):
            tau = f * h
            qf = q[i] + qd[i] * tau + 0.5 * u[i] * tau ** 2       # the interval's own path
            sig = mo.sigma_min(robot, qf, free_floating=True)
            assert abs(sig - eps) > SIGMA_GAP, (i, f, sig)
            assert bool(np.all(rows[j] >= 0)) == (sig >= eps), (i, f, sig, rows[j])
            sig_at[i, f] = sig
    assert min(sig_at[i, 1.0] for i in range(N)) >= eps          # every knot keeps the margin
    assert sig_at[k, 0.5] < 0.5 * eps                            # the crossing, at the midpoint
    assert [i for i in range(N) if sig_at[i, 0.5] < eps] == [k]
