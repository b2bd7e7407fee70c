"""Peer benchmark: crocoddyl's FDDP on ffplan's free-floating spatial reach problems.

Runs in its OWN environment (the PyPI crocoddyl 3.2.1 wheel is binary-
incompatible with pin 4.1.0; it works beside pin 4.0.0; docs/benchmarks.md)::

    bash tests/bench/setup_peer.sh          # makes .venv-peer with crocoddyl 3.2.1 + pin 4.0.0
    .venv-peer/bin/python tests/bench/peer_crocoddyl.py spatial7-reach [--json]

It does not import ffplan: it reads the problem TOML and the URDF itself, so
both planners solve the same problem.  Formulation (the standard crocoddyl
one): base unactuated (ActuationModelFloatingBase), joint torques as controls,
RK4 integration, running cost = control + joint-velocity regularisation,
terminal cost = end-effector translation residual (weight 1e6) + velocity.
The plan is then *replayed*: the torques are re-integrated with pin.aba and
RK4 at 10 substeps per interval, and the end-effector residual at the goal is
reported beside the solve time.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def load(name: str):
    import pinocchio as pin
    path = Path(name) if name.endswith(".toml") else REPO / "problems" / f"{name}.toml"
    prob = tomllib.loads(path.read_text())
    cat = tomllib.loads((REPO / "problems" / "robots" / "robots.toml").read_text())
    rob = cat[prob["robot"]]
    model = pin.buildModelFromUrdf(str(REPO / "problems" / "robots" / rob["urdf"]), pin.JointModelFreeFlyer())
    model.gravity = pin.Motion.Zero()
    return prob, model, model.getFrameId(rob["ee_frame"])


def rk4_replay(model, x0, us, dt, substeps=10):
    import pinocchio as pin
    data = model.createData()
    nq, nv = model.nq, model.nv
    q, v = x0[:nq].copy(), x0[nq:].copy()
    for u in us:
        tau = np.concatenate([np.zeros(6), u])
        h = dt / substeps
        for _ in range(substeps):
            a1 = pin.aba(model, data, q, v, tau)
            q2, v2 = pin.integrate(model, q, v * h / 2), v + a1 * h / 2
            a2 = pin.aba(model, data, q2, v2, tau)
            q3, v3 = pin.integrate(model, q, v2 * h / 2), v + a2 * h / 2
            a3 = pin.aba(model, data, q3, v3, tau)
            q4, v4 = pin.integrate(model, q, v3 * h), v + a3 * h
            a4 = pin.aba(model, data, q4, v4, tau)
            q = pin.integrate(model, q, h / 6 * (v + 2 * v2 + 2 * v3 + v4))
            v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    return q, v


def solve(name: str, w_goal: float = 1e6, maxiter: int = 300, duration: float | None = None) -> dict:
    import crocoddyl
    import pinocchio as pin
    prob, model, ee = load(name)
    start = prob["start"]
    q0 = np.asarray(start["q"], dtype=float)
    base0 = np.asarray(start.get("base", [0, 0, 0, 0, 0, 0, 1]), dtype=float)
    goal = np.asarray(prob["goal"]["ee_position"], dtype=float)
    T = duration if duration is not None else prob["horizon"]["duration"]
    if isinstance(T, dict):          # a duration range: FDDP needs a fixed T (bench_peer passes ours)
        T = (float(T["min"]) * float(T["max"])) ** 0.5
    T = float(T)
    N = int(prob["horizon"].get("intervals", 40))
    dt = T / N
    x0 = np.concatenate([base0, q0, np.zeros(model.nv)])
    t_build = time.perf_counter()
    state = crocoddyl.StateMultibody(model)
    act = crocoddyl.ActuationModelFloatingBase(state)
    nu = act.nu

    def costs(terminal: bool):
        c = crocoddyl.CostModelSum(state, nu)
        if terminal:
            c.addCost("goal", crocoddyl.CostModelResidual(
                state, crocoddyl.ResidualModelFrameTranslation(state, ee, goal, nu)), w_goal)
            wv = np.concatenate([np.zeros(model.nv), np.ones(model.nv)])
            c.addCost("rest", crocoddyl.CostModelResidual(
                state, crocoddyl.ActivationModelWeightedQuad(wv),
                crocoddyl.ResidualModelState(state, x0, nu)), 1e3)
        else:
            c.addCost("u", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu)), 1e-2)
            wv = np.concatenate([np.zeros(model.nv), np.ones(model.nv)])
            c.addCost("v", crocoddyl.CostModelResidual(
                state, crocoddyl.ActivationModelWeightedQuad(wv),
                crocoddyl.ResidualModelState(state, x0, nu)), 1e-1)
        return c

    def iam(terminal):
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, costs(terminal))
        return crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.four, 0.0 if terminal else dt)

    problem = crocoddyl.ShootingProblem(x0, [iam(False) for _ in range(N)], iam(True))
    solver = crocoddyl.SolverFDDP(problem)
    t_build = time.perf_counter() - t_build
    xs = [x0] * (N + 1)
    us = problem.quasiStatic([x0] * N)
    t0 = time.perf_counter()
    converged = bool(solver.solve(xs, us, maxiter, False))
    t_solve = time.perf_counter() - t0
    qf, vf = rk4_replay(model, x0, solver.us, dt)
    data = model.createData()
    pin.framesForwardKinematics(model, data, qf)
    res = float(np.linalg.norm(data.oMf[ee].translation - goal))
    pin.framesForwardKinematics(model, data, np.asarray(solver.xs[-1][: model.nq]))
    res_pred = float(np.linalg.norm(data.oMf[ee].translation - goal))
    return {"problem": name, "solver": "crocoddyl FDDP " + crocoddyl.__version__, "N": N,
            "build_s": t_build, "solve_s": t_solve, "converged": converged, "iterations": int(solver.iter),
            "ee_residual_pred_m": res_pred, "ee_residual_replayed_m": res, "goal_weight": w_goal,
            "pinocchio": pin.__version__}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("problems", nargs="*", default=["spatial6-reach", "spatial7-reach"])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--duration", type=float, default=None,
                    help="the horizon [s] (default the problem's; for a range the geometric mean of its bounds)")
    args = ap.parse_args(argv)
    out = [solve(p, duration=args.duration) for p in args.problems]
    if args.json:
        json.dump(out, sys.stdout)
    else:
        for r in out:
            print(f"{r['problem']}: {r['solver']} solve {r['solve_s'] * 1e3:.0f} ms, {r['iterations']} it, "
                  f"replayed ee residual {r['ee_residual_replayed_m']:.2e} m")


if __name__ == "__main__":
    main()
