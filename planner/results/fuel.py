"""Fuel accounting of a joint trajectory and a lower bound on the linear fuel.

**Fuel** (free-flying: the jets hold the base at its start pose):
``fuel = ∫ ||w_base||₁ dt`` with ``w_base`` the base wrench of
:func:`ffplan.planner.model.momentum.jet_wrench` in the base frame, split into the force
part (linear fuel [N s]) and the torque part (angular fuel [N m s]) — computed
by :func:`ffplan.planner.model.simulate.free_flying` on the cubic Hermite interpolant of the
knots.  Beside it, :func:`fuel_report` gives the attitude change the same joint
motion would cause with the jets off (free-floating,
:func:`ffplan.planner.model.simulate.free_floating`).

**Lower bound** (:func:`fuel_lower_bound`).  With the base held at rest it
carries no momentum, so the system's linear momentum is that of the arm,
``P(t) = m_arm ċ_arm(t)``, and the jet force is the only external force:
``f(t) = dP/dt``.  Rest to rest, ``P(0) = P(T) = 0``.  For every base-frame
component i:

* ``∫₀ᵀ |f_i| dt ≥ TV(P_i) ≥ 2 max_t |P_i(t)|`` (P_i must rise from 0 to its
  extreme value and come back to 0: the total variation is at least twice the
  peak);
* ``|Δ_i| = |∫₀ᵀ P_i dt| ≤ T max_t |P_i|`` with ``Δ = m_arm Δc_arm``
  (= ``m_total Δc`` of the system CM, the base being fixed).

Hence ``∫₀ᵀ |f_i| dt ≥ 2 m_arm |Δc_arm,i| / T`` for each component, and summing
the components (the L1 norm of the fuel definition):

    fuel_lin ≥ (2 m_arm / T) ||Δc_arm||₁  ≥  (2 m_arm / T) ||Δc_arm||₂.

The L1 form (base-frame components, the same components as the fuel) is the
tighter one and is used.  Any path that puts the end effector at F ends on the
locus {q : p_E(q) = F}, so minimising the right-hand side over that locus
bounds the linear fuel of *every* rest-to-rest path of duration T to F, and
the total fuel (linear + angular) a fortiori.  The bound is attained only in
the limit of impulsive jets (a kick at t = 0, coasting, a kick at t = T),
which smooth joint motions cannot produce.  The minimisation is a small NLP
(CasADi + Ipopt over the twin's ``ee_pos`` and ``com_local``, L1 by slack
variables, joint limits) solved from several seeded starts; any feasible end
configuration supplied in ``extra_starts`` (e.g. the ends of the compared
paths) is also evaluated, so the reported minimum never exceeds the bound at
those ends.  Being a multi-start local search it can miss a lower branch of
the locus; the value reported is the smallest found.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ffplan.planner.errors import UnreachableGoalError
from ffplan.planner.model import simulate
from ffplan.planner.model.robot import Robot, attitude_distance
from ffplan.planner.model.twin import get_twin
from ffplan.planner.results.replay import robot_for_plan

log = logging.getLogger(__name__)

IPOPT_OPTS = {"print_time": 0, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
              "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 300, "ipopt.mumps_scaling": 0}
LOCUS_TOL_M = 1e-7        # an end configuration counts as reaching F within this [m]
DEFAULT_STARTS = 16


@dataclass
class FuelReport:
    """Fuel and disturbance of a joint trajectory (see the module docstring).

    Attributes:
        fuel, fuel_linear, fuel_angular: ∫||w||₁ dt and its force / torque parts [N s], [N m s].
        ff_attitude_change_rad: free-floating base attitude change at the end [rad].
        ff_attitude_max_rad: largest free-floating attitude change along the way [rad].
        ee_error_m: |p_E(q(T)) - F| with the base held [m] (nan without a goal).
        t: wrench sample times [s]. Shape (K,).
        wrench: jet wrench in the base frame [N, N m]. Shape (K, 3|6).
        ff_base: free-floating base pose at the knots. Shape (N+1, 3|7).
    """

    fuel: float
    fuel_linear: float
    fuel_angular: float
    ff_attitude_change_rad: float
    ff_attitude_max_rad: float
    ee_error_m: float
    t: np.ndarray = field(repr=False)
    wrench: np.ndarray = field(repr=False)
    ff_base: np.ndarray = field(repr=False)

    def summary(self) -> dict:
        return {"fuel": self.fuel, "fuel_linear": self.fuel_linear, "fuel_angular": self.fuel_angular,
                "ff_attitude_change_rad": self.ff_attitude_change_rad,
                "ff_attitude_max_rad": self.ff_attitude_max_rad, "ee_error_m": self.ee_error_m}


def fuel_report(robot: Robot, t, q, qd, base0, goal=None, substeps: int = 16) -> FuelReport:
    """Fuel (jets holding the base at ``base0``) and free-floating attitude change of knots ``(t, q, qd)``.

    Args:
        t: knot times [s]. Shape (N+1,).
        q, qd: joint knots [rad], [rad/s]. Shape (N+1, n) (cubic Hermite in between).
        base0: base pose in W. Shape (3,) or (7,).
        goal: end-effector goal in W [m] (for ``ee_error_m``). Shape (d,).
        substeps: Simpson sub-intervals (fuel) / RK4 steps (free-floating) per knot interval.
    """
    base0 = np.asarray(base0, dtype=float)
    fl = simulate.free_flying(robot, t, q, qd, base0, samples_per_interval=substeps)
    ff = simulate.free_floating(robot, t, q, qd, base0, substeps=substeps)
    att = np.array([attitude_distance(robot, b, base0) for b in ff.base])
    ee_err = float("nan") if goal is None else float(np.linalg.norm(fl.ee[-1] - np.asarray(goal, dtype=float)))
    return FuelReport(fuel=float(fl.fuel), fuel_linear=float(fl.fuel_linear), fuel_angular=float(fl.fuel_angular),
                      ff_attitude_change_rad=float(att[-1]), ff_attitude_max_rad=float(att.max()),
                      ee_error_m=ee_err, t=fl.t, wrench=fl.wrench, ff_base=ff.base)


def fuel_report_plan(plan, robot: Robot | None = None, goal=None, substeps: int = 16) -> FuelReport:
    """:func:`fuel_report` of a :class:`~ffplan.planner.results.plan.Plan`, base held at ``plan.base[0]``."""
    if robot is None:
        robot = robot_for_plan(plan)
    if goal is None and isinstance(plan.goal, dict) and plan.goal.get("ee_position") is not None:
        goal = plan.goal["ee_position"]
    return fuel_report(robot, plan.t, plan.q, plan.qd, np.asarray(plan.base)[0], goal=goal, substeps=substeps)


def _arm_com_local(robot: Robot, q) -> np.ndarray:
    """Arm CM in the base frame [m] (from the system CM, the base CM being fixed). Shape (3,)."""
    c = robot.com(robot.identity_base(), q)
    cb = np.asarray(robot.model.inertias[1].lever, dtype=float)
    return (robot.total_mass * c - robot.base_mass * cb) / robot.arm_mass


def _ncomp(robot: Robot) -> int:
    return 2 if robot.planar else 3


def path_end_bound(robot: Robot, q0, q_end, T: float) -> float:
    """(2 m_arm / T) ||c_arm(q_end) - c_arm(q0)||₁ [N s]: the linear-fuel bound of paths ending at ``q_end``."""
    d = _arm_com_local(robot, q_end) - _arm_com_local(robot, q0)
    return float(2.0 * robot.arm_mass / T * np.sum(np.abs(d[: _ncomp(robot)])))


@dataclass
class LowerBound:
    """Result of :func:`fuel_lower_bound`.

    Attributes:
        value: min over the IK locus of (2 m_arm / T) ||Δc_arm||₁ [N s].
        value_l2: the weaker (2 m_arm / T) ||Δc_arm||₂ at the same end [N s].
        q_final: the minimising end configuration [rad]. Shape (n,).
        dc_arm: its arm-CM displacement in the base frame [m]. Shape (2|3,).
        starts, converged: NLP starts tried / converged onto the locus.
        source: ``"nlp"`` or ``"extra_start"`` (the minimum was a supplied end).
    """

    value: float
    value_l2: float
    q_final: np.ndarray
    dc_arm: np.ndarray
    T: float
    starts: int
    converged: int
    source: str

    def to_dict(self) -> dict:
        return {"value": self.value, "value_l2": self.value_l2, "q_final": self.q_final.tolist(),
                "dc_arm_m": self.dc_arm.tolist(), "T_s": self.T, "starts": self.starts,
                "converged": self.converged, "source": self.source,
                "formula": "fuel_lin >= (2 m_arm / T) * ||c_arm(q_final) - c_arm(q0)||_1, min over p_E(q_final) = F"}


def _build_nlp(robot: Robot):
    cache = robot.__dict__.setdefault("_fuel_bound_nlp", {})
    if "solver" in cache:
        return cache["solver"]
    tw = get_twin(robot)
    n, k = robot.n, _ncomp(robot)
    q = ca.SX.sym("q", n)
    u = ca.SX.sym("u", k)
    par = ca.SX.sym("p", robot.ee_dim + k)       # [F_local; c_arm(q0)]
    cb = np.asarray(robot.model.inertias[1].lever, dtype=float)
    c_arm = (robot.total_mass * tw.com_local(q) - robot.base_mass * ca.DM(cb)) / robot.arm_mass
    d = c_arm[:k] - par[robot.ee_dim:]
    g = ca.vertcat(tw.ee_pos(ca.DM(robot.identity_base()), q) - par[: robot.ee_dim], u - d, u + d)
    nlp = {"x": ca.vertcat(q, u), "p": par, "f": ca.sum1(u), "g": g}
    solver = ca.nlpsol("fuel_bound", "ipopt", nlp, IPOPT_OPTS)
    cache["solver"] = solver
    return solver


def fuel_lower_bound(robot: Robot, q0, goal_local, T: float, *, starts: int = DEFAULT_STARTS, seed: int = 0,
                     extra_starts=()) -> LowerBound:
    """Minimum over the IK locus of the linear-fuel bound (module docstring).

    Args:
        q0: initial joint angles [rad]. Shape (n,).
        goal_local: end-effector goal F in the held base frame [m]. Shape (d,).
        T: manoeuvre time [s].
        starts: seeded random NLP starts (plus ``q0`` and every ``extra_starts``).
        extra_starts: end configurations to try (and to evaluate directly when on the locus). Shape (n,) each.
    """
    q0 = np.asarray(q0, dtype=float)
    F = np.asarray(goal_local, dtype=float)
    k = _ncomp(robot)
    scale = 2.0 * robot.arm_mass / T
    c0 = _arm_com_local(robot, q0)[:k]
    solver = _build_nlp(robot)
    rng = np.random.default_rng(seed)
    extra = [np.asarray(e, dtype=float) for e in extra_starts]
    inits = [q0] + extra + [robot.random_q(rng, margin=0.05) for _ in range(starts)]
    lbx = np.concatenate([robot.lower, np.zeros(k)])
    ubx = np.concatenate([robot.upper, np.full(k, np.inf)])
    lbg = np.concatenate([np.zeros(robot.ee_dim), np.zeros(2 * k)])
    ubg = np.concatenate([np.zeros(robot.ee_dim), np.full(2 * k, np.inf)])
    best = (np.inf, None, "none")
    conv = 0
    for e in extra:          # supplied ends on the locus: their own bound is a candidate
        if np.linalg.norm(robot.ee_local(e) - F) < LOCUS_TOL_M:
            v = float(np.sum(np.abs(_arm_com_local(robot, e)[:k] - c0)))
            if v < best[0]:
                best = (v, e.copy(), "extra_start")
    for qi in inits:
        qi = np.clip(qi, robot.lower, robot.upper)
        ui = np.abs(_arm_com_local(robot, qi)[:k] - c0) + 1e-3
        sol = solver(x0=np.concatenate([qi, ui]), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg,
                     p=np.concatenate([F, c0]))
        x = np.asarray(sol["x"]).ravel()
        qs = x[: robot.n]
        if not solver.stats().get("success", False):
            continue
        if np.linalg.norm(robot.ee_local(qs) - F) > LOCUS_TOL_M:
            continue
        if np.any(qs < robot.lower - 1e-8) or np.any(qs > robot.upper + 1e-8):
            continue
        conv += 1
        v = float(np.sum(np.abs(_arm_com_local(robot, qs)[:k] - c0)))
        if v < best[0]:
            best = (v, qs.copy(), "nlp")
    if best[1] is None:
        raise UnreachableGoalError("no configuration reaching the goal was found for the fuel lower bound",
                                   field="goal.ee_position", value=F.tolist())
    dc = _arm_com_local(robot, best[1])[:k] - c0
    log.debug("fuel lower bound %.4g N s (%d/%d starts converged, %s)", scale * best[0], conv, len(inits),
              best[2])
    return LowerBound(value=scale * best[0], value_l2=float(scale * np.linalg.norm(dc)), q_final=best[1],
                      dc_arm=dc, T=float(T), starts=len(inits), converged=conv, source=best[2])
