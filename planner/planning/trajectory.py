"""Plan arrays from an NLP solution: the "plan arrays" step of the plan pipeline.

The joints come from the solution's knots; the base pose of a free-floating robot from the
CM relation (the system CM stays at its start value ``c0``, the attitude is the solution's),
that of a free-flying one is held at the start pose; the end effector from pinocchio.  The
fuel a free-flying plan claims is the OCP's own Gauss quadrature of the twin's jet wrench.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.model.batch import coms, ee_positions
from ffplan.planner.model.robot import normalize_quaternion
from ffplan.planner.ocp import gauss
from ffplan.planner.ocp.structure import OCP

__all__ = ["final_time", "knot_times", "interval_states", "trajectory", "fuel_claim"]


def final_time(ocp: OCP, sol: dict) -> float:
    """The plan's duration [s]: the solution's final time when free, else the problem's."""
    return float(sol["T"][0]) if ocp.structure.free_time else ocp.duration


def knot_times(ocp: OCP, T: float) -> np.ndarray:
    """The plan's knot times over duration ``T`` [s] (evenly spaced). Shape (N+1,)."""
    return np.linspace(0.0, T, ocp.structure.N + 1)


def interval_states(ocp: OCP, sol: dict, fractions) -> tuple[np.ndarray, np.ndarray]:
    """The joints [rad] and rates [rad/s] of an NLP point (``sol``: its unpacked ``q, qd, u``
    and duration) at ``fractions`` of every interval (shape (F,), 0 its start, 1 its end): the
    interval's exact double integrator (:func:`ffplan.planner.ocp.gauss.joint_path`).
    Shapes (N, F, n)."""
    q, qd, u = (np.asarray(sol[k], dtype=float) for k in ("q", "qd", "u"))
    h = final_time(ocp, sol) / len(u)
    tau = (np.asarray(fractions, dtype=float) * h)[None, :, None]
    return gauss.joint_path(q[:-1, None], qd[:-1, None], u[:, None], tau)


def _free_floating_base(ocp: OCP, sol: dict, q, base) -> None:
    """Base poses from the CM relation ``c0 = p_b + R c_loc(q)`` (in place; ``c_loc`` the CM
    in the base frame, all knots in one pinocchio pass)."""
    robot = ocp.robot
    c_loc = coms(robot, None, q)                                   # (N+1, 3) [m]
    att = np.asarray(sol["att"], dtype=float)
    if robot.planar:
        th = att[:, 0]
        c, s = np.cos(th), np.sin(th)
        base[:, 0] = ocp.c0[0] - (c * c_loc[:, 0] - s * c_loc[:, 1])
        base[:, 1] = ocp.c0[1] - (s * c_loc[:, 0] + c * c_loc[:, 1])
        base[:, 2] = th
        return
    for k in range(len(q)):
        quat = normalize_quaternion(att[k])
        base[k, :3] = ocp.c0 - robot.base_rotation(np.r_[0, 0, 0, quat]) @ c_loc[k]
        base[k, 3:7] = quat


def trajectory(ocp: OCP, sol: dict, T: float):
    """Plan arrays ``(t, q, qd, base, ee)`` from an NLP solution over duration ``T`` [s].

    Shapes: t (N+1,) [s]; q (N+1, n) [rad]; qd (N+1, n) [rad/s]; base (N+1, 3|7) in W
    (planar ``[x, y, theta]``, spatial ``[x y z qx qy qz qw]``); ee (N+1, 2|3) [m] in W.
    """
    robot, s = ocp.robot, ocp.structure
    N = s.N
    t = knot_times(ocp, T)
    q, qd = sol["q"], sol["qd"]
    base0 = np.asarray(ocp.problem.start.base, dtype=float)
    base = np.repeat(base0[None], N + 1, axis=0)
    if s.free_floating:
        _free_floating_base(ocp, sol, q, base)
    ee = ee_positions(robot, base, q)
    return t, q, qd, base, ee


def fuel_claim(ocp: OCP, tr: gauss.Transcription, sol: dict, T: float) -> dict:
    """Fuel ``int |w|_1 dt`` by the OCP's own Gauss quadrature of the twin's jet wrench:
    ``{"fuel", "fuel_linear", "fuel_angular"}`` [N s and N m s]."""
    s = ocp.structure
    N, h = s.N, T / s.N
    _, wq = gauss.gauss_legendre(s.nodes)
    nlin = 2 if s.planar else 3
    lin = ang = 0.0
    for k in range(N):
        _, W = tr.node_values(sol["q"][k], sol["qd"][k], sol["u"][k], h)
        W = np.abs(np.asarray(W))
        lin += h * float(np.dot(wq, W[:nlin].sum(axis=0)))
        ang += h * float(np.dot(wq, W[nlin:].sum(axis=0)))
    return {"fuel": lin + ang, "fuel_linear": lin, "fuel_angular": ang}
