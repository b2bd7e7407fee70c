"""The shortest EDM path: a joint path in null(z2) from q0 to the goal locus, by NLP.

The path is a cubic Hermite spline in a path parameter sigma in [0, 1] with ``K``
segments; its energy ``int |dq/dsigma|^2 dsigma`` (the shortest path, at constant speed) is
minimised subject to ``q(0) = q0``, ``p_E(q(1)) = F`` (base frame), the joint limits, and
the tangent in null(z2) at the knots and at :data:`INTERIOR_TAUS` of every segment.
null(z2) is imposed as ``K_q(q) q' = 0`` with the CasADi twin's angular-momentum map
(base angular momentum about the CM ``K_w omega + K_q qd``, ``z2 = -K_w^-1 K_q``, ``K_w``
invertible): the same null space without a symbolic solve.  CasADi + Ipopt, solved from
several seeds; the best converged solution wins.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ffplan.planner.baselines.geometric_path import hermite_derivative, hermite_point
from ffplan.planner.baselines.task import BaselineTask
from ffplan.planner.model.robot import Robot
from ffplan.planner.model.twin import get_twin

__all__ = ["INTERIOR_TAUS", "shortest_nlp", "shortest_path"]

INTERIOR_TAUS = (0.5,)          # null(z2) is imposed at these points of every NLP segment too
IPOPT_OPTS = {"print_time": 0, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
              "ipopt.constr_viol_tol": 1e-11, "ipopt.max_iter": 500, "ipopt.mumps_scaling": 0}
GOAL_TOL_M = 1e-7               # a solution counts when its end is this close to F [m]


def shortest_nlp(robot: Robot, K: int):
    """``(solver, lbg, ubg)``: the Ipopt solver of the shortest path with ``K`` segments (module
    docstring), built once per robot and K (kept on the robot object); parameters ``[q0; F]``."""
    cache = robot.__dict__.setdefault("_edm_nlp", {})
    if K in cache:
        return cache[K]
    tw = get_twin(robot)
    n, h = robot.n, 1.0 / K
    qs, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    _, Kq = tw.ang_momentum_map(qs)
    res = ca.Function("res", [qs, dq], [Kq @ dq])
    Q = ca.SX.sym("Q", n, K + 1)
    D = ca.SX.sym("D", n, K + 1)
    par = ca.SX.sym("p", n + robot.ee_dim)        # [q0; F_local]
    P0, P1, M0, M1 = Q[:, :-1], Q[:, 1:], D[:, :-1], D[:, 1:]

    def at(tau):        # Hermite point and derivative inside every segment
        return (hermite_point(P0, P1, M0, M1, h, tau), hermite_derivative(P0, P1, M0, M1, h, tau))

    g_knot = ca.vec(res.map(K + 1)(Q, D))
    g_int = []
    for tau in INTERIOR_TAUS:
        Qi, Di = at(tau)
        g_int.append(ca.vec(res.map(K)(Qi, Di)))
    Qm, Dm = at(0.5)
    g_end = tw.ee_pos(ca.DM(robot.identity_base()), Q[:, -1]) - par[n:]
    g_start = Q[:, 0] - par[:n]
    energy = h / 6 * (ca.sumsqr(D[:, :-1]) + 4 * ca.sumsqr(Dm) + ca.sumsqr(D[:, 1:]))
    g = ca.vertcat(g_start, g_end, g_knot, *g_int, ca.vec(Qm))
    x = ca.vertcat(ca.vec(Q), ca.vec(D))
    solver = ca.nlpsol("edm_shortest", "ipopt", {"x": x, "p": par, "f": energy, "g": g}, IPOPT_OPTS)
    m = 1 if robot.planar else 3
    n_eq = n + robot.ee_dim + m * (K + 1 + len(INTERIOR_TAUS) * K)
    lo = np.concatenate([np.zeros(n_eq), np.tile(robot.lower, K)])
    hi = np.concatenate([np.zeros(n_eq), np.tile(robot.upper, K)])
    cache[K] = (solver, lo, hi)
    return cache[K]


def shortest_path(task: BaselineTask, seeds, K: int):
    """Solve the shortest-path NLP from each seed ``(name, (Q, D))`` (Hermite data, shapes (K+1, n)).

    Returns ``(best, tried)``: ``best = (energy, Q, D, seed name)`` of the lowest-energy converged
    solution (or None) and one record per seed (status, energy, iterations, ok).
    """
    robot = task.robot
    solver, lbg, ubg = shortest_nlp(robot, K)
    n = robot.n
    lbx = np.concatenate([np.tile(robot.lower, K + 1), np.full(n * (K + 1), -np.inf)])
    ubx = np.concatenate([np.tile(robot.upper, K + 1), np.full(n * (K + 1), np.inf)])
    par = np.concatenate([task.q0, task.goal_local])
    best = None
    tried = []
    for name, (Qs, Ds) in seeds:
        x0 = np.concatenate([Qs.T.ravel(order="F"), Ds.T.ravel(order="F")])
        sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, p=par)
        st = solver.stats()
        x = np.asarray(sol["x"]).ravel()
        Q = x[: n * (K + 1)].reshape(K + 1, n)
        D = x[n * (K + 1):].reshape(K + 1, n)
        ok = bool(st.get("success", False)) and np.linalg.norm(robot.ee_local(Q[-1]) - task.goal_local) < GOAL_TOL_M
        tried.append({"seed": name, "status": st.get("return_status"), "energy": float(sol["f"]),
                      "iterations": int(st.get("iter_count", -1)), "ok": ok})
        if ok and (best is None or float(sol["f"]) < best[0]):
            best = (float(sol["f"]), Q, D, name)
    return best, tried
