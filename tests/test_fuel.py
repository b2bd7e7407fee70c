"""Fuel accounting and the linear-fuel lower bound (ffplan.planner.results.fuel).

Ground truth: pinocchio.  The jet force is checked against Newton's law for
the arm's centre of mass (m_arm c̈_arm from pinocchio's centerOfMass,
differentiated numerically), independently of the RNEA wrench; the bound
(fuel_lin ≥ 2 m_arm |Δc_arm|₁ / T) is checked on seeded random rest-to-rest
motions with three different time laws, and its minimisation over the IK
locus against random IK solutions.
"""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.baselines.edm_path import edm_path
from ffplan.planner.baselines.straight_path import ik, straight_path
from ffplan.planner.baselines.task import task_from_problem
from ffplan.planner.baselines.time_law import half_sine
from ffplan.planner.results import fuel as fu
from ffplan.planner.model import simulate
from ffplan.planner.errors import UnreachableGoalError
from ffplan.planner.model.robot import get_robot

SEED = 5
TOL_NEWTON = 1e-4         # jet force vs m_arm c_arm'' (relative to the peak force) [-]
TOL_LOCUS = 1e-7          # the bound's end configuration reaches F [m]
TOL_FUEL_SPLIT = 1e-12    # fuel = linear + angular [N s]


def _law(kind, s):
    """Rest-to-rest time laws on s in [0, 1]: (sigma, dsigma/ds)."""
    if kind == "quintic":
        return 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4
    if kind == "half-sine":
        return (1 - np.cos(np.pi * s)) / 2, np.pi / 2 * np.sin(np.pi * s)
    if kind == "bang-coast":     # smooth steps: accelerate in the first 10 %, coast, brake in the last 10 %
        a = 0.1
        x = np.clip(s, 0, 1)
        v = np.where(x < a, np.sin(np.pi * x / (2 * a)) ** 2,
                     np.where(x > 1 - a, np.sin(np.pi * (1 - x) / (2 * a)) ** 2, 1.0))
        # position by cumulative trapezoid on a fine grid, normalised
        g = np.linspace(0, 1, 20001)
        vg = np.where(g < a, np.sin(np.pi * g / (2 * a)) ** 2,
                      np.where(g > 1 - a, np.sin(np.pi * (1 - g) / (2 * a)) ** 2, 1.0))
        pg = np.concatenate([[0], np.cumsum((vg[1:] + vg[:-1]) / 2 * np.diff(g))])
        return np.interp(x, g, pg) / pg[-1], v / pg[-1]
    raise ValueError(kind)


def _motion(q0, q1, T, kind, N=200):
    t = np.linspace(0, T, N + 1)
    sg, dsg = _law(kind, t / T)
    return t, q0 + np.outer(sg, q1 - q0), np.outer(dsg / T, q1 - q0)


@pytest.mark.parametrize("name", ["planar3", "spatial7"])
def test_jet_force_is_newton_for_the_arm_cm(name):
    r = get_robot(name)
    rng = np.random.default_rng(SEED)
    q0, q1 = r.random_q(rng, 0.5), r.random_q(rng, 0.5)
    T = 2.0
    t, q, qd = _motion(q0, q0 + 0.5 * (q1 - q0), T, "quintic", N=40)
    base0 = r.random_base(rng)
    rep = fu.fuel_report(r, t, q, qd, base0)
    R = r.base_rotation(base0)
    nlin = 2 if r.planar else 3
    h = 1e-4
    worst, peak = 0.0, float(np.max(np.abs(rep.wrench[:, :nlin])))
    for k in range(7, len(rep.t) - 7, 37):
        tk = rep.t[k]
        if np.min(np.abs(t - tk)) < 2 * h:          # qdd jumps at knots: stay inside an interval
            continue
        c = [r.com(base0, simulate.hermite(t, q, qd, tk + d)[0]) for d in (-h, 0, h)]
        acc = (c[0] - 2 * c[1] + c[2]) / h**2       # system CM acceleration in W
        force_w = r.total_mass * acc                # = m_arm c_arm'' (base held)
        force_local = (R.T @ force_w)[:nlin]
        worst = max(worst, float(np.max(np.abs(force_local - rep.wrench[k, :nlin]))))
    print(f"\n{name}: |jet force - m c''| <= {worst:.2e} N (peak {peak:.3g} N)")
    assert worst < TOL_NEWTON * peak
    assert abs(rep.fuel - rep.fuel_linear - rep.fuel_angular) < TOL_FUEL_SPLIT


@pytest.mark.parametrize("name", ["planar3", "spatial7"])
def test_bound_holds_for_random_rest_to_rest_motions(name):
    r = get_robot(name)
    rng = np.random.default_rng(SEED + 1)
    ratios = []
    for trial in range(4):
        q0, q1 = r.random_q(rng, 0.3), r.random_q(rng, 0.3)
        T = float(rng.uniform(1.0, 3.0))
        for kind in ("half-sine", "quintic", "bang-coast"):
            t, q, qd = _motion(q0, q1, T, kind)
            rep = fu.fuel_report(r, t, q, qd, r.identity_base(), substeps=8)
            b = fu.path_end_bound(r, q0, q1, T)
            ratios.append((kind, rep.fuel_linear / b))
            assert rep.fuel_linear >= b, (trial, kind, rep.fuel_linear, b)
    by = {k: min(x for kk, x in ratios if kk == k) for k in ("half-sine", "quintic", "bang-coast")}
    print(f"\n{name}: min linear fuel / bound by time law: " + ", ".join(f"{k} {v:.2f}" for k, v in by.items()))
    # the more impulsive the law, the closer to the bound (the bound is the impulsive limit)
    assert by["bang-coast"] < by["half-sine"]


@pytest.mark.parametrize("problem", ["planar3-edm", "spatial7-fuel"])
def test_lower_bound_minimises_over_the_ik_locus(problem):
    task = task_from_problem(problem)
    r = task.robot
    lb = fu.fuel_lower_bound(r, task.q0, task.goal_local, task.T, starts=8, seed=1)
    assert np.linalg.norm(r.ee_local(lb.q_final) - task.goal_local) < TOL_LOCUS
    assert np.all(lb.q_final >= r.lower - 1e-9) and np.all(lb.q_final <= r.upper + 1e-9)
    assert lb.value == pytest.approx(fu.path_end_bound(r, task.q0, lb.q_final, task.T), rel=1e-9)
    assert lb.value_l2 <= lb.value + 1e-12
    # no random IK solution (from seeded starts) has a smaller bound than the minimum found
    rng = np.random.default_rng(SEED + 2)
    others = []
    for _ in range(30):
        try:
            qf = ik(r, task.goal_local, r.random_q(rng, 0.2))
        except UnreachableGoalError:      # an IK start that does not converge is skipped
            continue
        if np.all(qf >= r.lower) and np.all(qf <= r.upper):
            others.append(fu.path_end_bound(r, task.q0, qf, task.T))
    print(f"\n{problem}: bound {lb.value:.4g} N s ({lb.converged}/{lb.starts} starts); "
          f"{len(others)} random IK ends: min {min(others):.4g}, median {np.median(others):.4g}")
    assert len(others) >= 5
    assert lb.value <= min(others) + 1e-9


def test_extra_starts_are_candidates():
    """An end configuration passed in extra_starts bounds the reported minimum from above."""
    task = task_from_problem("planar3-edm")
    r = task.robot
    qf = ik(r, task.goal_local, task.q0)
    lb = fu.fuel_lower_bound(r, task.q0, task.goal_local, task.T, starts=0, extra_starts=[qf])
    assert lb.value <= fu.path_end_bound(r, task.q0, qf, task.T) + 1e-12


def test_free_floating_attitude_of_a_null_space_motion_is_zero():
    """fuel_report's free-floating attitude: ~0 along an in-null(z2) path, not for a generic one."""
    task = task_from_problem("planar3-edm", {"goal": {"ee_position": [0.69, 0.88]}})
    path = edm_path(task, method="resolved-rate")
    t, q, qd = half_sine(path, task.T, 100)
    rep = fu.fuel_report(task.robot, t, q, qd, task.base0, goal=task.goal)
    t2, q2, qd2 = half_sine(straight_path(task), task.T, 100)
    rep2 = fu.fuel_report(task.robot, t2, q2, qd2, task.base0, goal=task.goal)
    print(f"\nattitude change: null-space path {rep.ff_attitude_max_rad:.2e} rad, straight {rep2.ff_attitude_max_rad:.3e}")
    assert rep.ff_attitude_max_rad < 1e-6
    assert rep2.ff_attitude_max_rad > 1e-2
    assert rep.ee_error_m < 1e-8 and rep2.ee_error_m < 1e-8
