"""ffplan.planner.ocp.path_terms.ObstacleClearance: the OCP's obstacle rows are the exact distance
of every whole link to the obstacle (coal on pinocchio placements), at the Gauss nodes and the end
knot of every interval, less the radius and the margin."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ffplan.planner.model.geometry import arm_segments
from ffplan.planner.ocp import gauss
from ffplan.planner.ocp.blocks import get_blocks
from ffplan.planner.ocp.path_terms import SMOOTH_M
from ffplan.planner.ocp.structure import OBSTACLE_MARGIN_M, build_ocp
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.dense_check import segment_obstacle_distance

TOL_ROW_M = 1e-9      # row vs coal distance less radius and margin, beyond the smoothing [m]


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
