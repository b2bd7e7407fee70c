"""The reachable shell: ffplan.planner.analysis.reach (one radius computation for the goal check
and the PIW) and ffplan.planner.problem.reach (the goal check of a problem).

Ground truth is pinocchio: forward kinematics and CM of the robots, and an independent IK of
every shipped goal.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.analysis.reach import ReachCache, model_fingerprint, reachable_radii
from ffplan.planner.analysis.piw import planning_piw
from ffplan.planner.errors import UnreachableGoalError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import load_robot
from ffplan.planner.planning.ompl_seed import WorkspaceRegion
from ffplan.planner.problem import reach as problem_reach
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.problem.reach import reach_radii

SHIPPED = ["planar2-pdw", "planar3-edm", "planar3-obstacle", "planar3-reach", "planar3-time",
           "spatial6-reach", "spatial7-fuel", "spatial7-reach"]
TOL_IK_M = 1e-8          # IK residual that counts as "the goal is reachable" [m]
TOL_REACH_SAMPLED_M = 0.02   # sampled max radius may fall short of reach_radii's by at most this [m]
TOL_REACH_OVER_M = 1e-9      # ... and may never exceed it


def _fd_jac(f, x, h=1e-7):
    f0 = f(x)
    return np.array([(f(x + h * e) - f0) / h for e in np.eye(len(x))]).T

def _dls(f, x0, lo, hi, iters=300):
    x = np.array(x0, dtype=float)
    for _ in range(iters):
        e = f(x)
        if np.linalg.norm(e) < 1e-12:
            break
        J = _fd_jac(f, x)
        x = np.clip(x - J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(len(e)), e), lo, hi)
    return x, float(np.linalg.norm(f(x)))

@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_goal_reachable_by_ik(name):
    """Sanity check of every shipped goal with an independent IK on the pinocchio model.

    free-flying: fixed-base IK with the base at its start pose.  free-floating: the
    Virtual-Manipulator relation with the CM fixed at its start value,
    ``c0 + R(att) (p_E(q) - c(q))_base = goal``; planar robots solve for the attitude too
    (planar2-pdw needs a rotated base), spatial ones keep the start attitude.
    """
    p = load_problem(name)
    r = p.robot_model()
    g = p.goal.ee_position
    d = r.ee_dim
    rng = np.random.default_rng(0)
    b0 = np.array(p.start.base)
    if p.mode == "free-flying":
        f = lambda q: r.ee_position(b0, q) - g                           # noqa: E731
        lo, hi, x0 = r.lower, r.upper, p.start.q
    elif r.planar:
        c0 = p.start_com()[:2]

        def f(x):
            b = np.array([0.0, 0.0, x[-1]])
            qq = x[:-1]
            return r.ee_position(b, qq) - r.com(b, qq)[:2] + c0 - g
        lo = np.append(r.lower, -10.0)
        hi = np.append(r.upper, 10.0)
        x0 = np.append(p.start.q, p.start.base[2])
    else:
        c0 = p.start_com()[:3]
        f = lambda q: r.ee_position(b0, q) - r.com(b0, q)[:3] + c0 - g   # noqa: E731
        lo, hi, x0 = r.lower, r.upper, p.start.q
    best = math.inf
    for k in range(10):
        start = x0 if k == 0 else rng.uniform(lo, hi)
        _, res = _dls(f, start, lo, hi)
        best = min(best, res)
        if best < TOL_IK_M:
            break
    print(f"{name}: IK residual {best:.2e} m (d = {d})")
    assert best < TOL_IK_M

@pytest.mark.parametrize("robot_name", ["planar2", "planar3", "spatial7"])
def test_reach_radii_bound_sampled_radii(robot_name, robots):
    """reach_radii's r_max is never exceeded by sampled configurations and is close to their max."""
    r = robots[robot_name]
    rmin, rmax = reach_radii(r, "cm")
    rng = np.random.default_rng(7)
    R = np.array([mo.ee_cm_distance(r, rng.uniform(r.lower, r.upper)) for _ in range(1500)])
    print(f"{robot_name}: reach about the CM [{rmin:.4f}, {rmax:.4f}] m, sampled max {R.max():.4f}")
    assert R.max() <= rmax + TOL_REACH_OVER_M
    assert R.min() >= rmin - TOL_REACH_OVER_M
    assert rmax - R.max() < TOL_REACH_SAMPLED_M


def _mount_radius(r, q):
    pin.framesForwardKinematics(r.model, r.data, r.qfull(r.identity_base(), q))
    k = r.ee_dim
    return float(np.linalg.norm(r.data.oMf[r.ee_id].translation[:k] - r.data.oMi[2].translation[:k]))


@pytest.mark.parametrize("robot_name", ["planar3", "spatial6"])
def test_mount_radii_bound_sampled_radii(robot_name, robots):
    r = robots[robot_name]
    rmin, rmax = reach_radii(r, "mount")
    rng = np.random.default_rng(8)
    R = np.array([_mount_radius(r, rng.uniform(r.lower, r.upper)) for _ in range(1500)])
    print(f"{robot_name}: reach about the mount [{rmin:.4f}, {rmax:.4f}] m, sampled [{R.min():.4f}, {R.max():.4f}]")
    assert R.max() <= rmax + TOL_REACH_OVER_M and R.min() >= rmin - TOL_REACH_OVER_M
    assert rmax - R.max() < TOL_REACH_SAMPLED_M


def test_goal_check_and_piw_share_one_computation(robots):
    """The PIW's reachable interval is the goal check's (same function, same joint box)."""
    r = robots["planar3"]
    assert tuple(planning_piw(r, True).reachable) == pytest.approx(reach_radii(r, "cm", True), abs=1e-12)
    assert reach_radii(r, "cm", False) == reachable_radii(r, "full")


def test_reach_cache_is_keyed_by_the_model_numbers(robots):
    r = robots["planar3"]
    cache = ReachCache()
    a = reachable_radii(r, "limits", cache=cache)
    twin = load_robot(r.urdf_path, r.root, r.ee_frame)
    assert model_fingerprint(twin) == model_fingerprint(r)
    assert reachable_radii(twin, "limits", cache=cache) == a and len(cache) == 1
    I = twin.model.inertias[1]      # a heavier spacecraft: the CM moves towards it, away from the hand
    twin.model.inertias[1] = pin.Inertia(4.0 * I.mass, I.lever, 4.0 * I.inertia)
    b = reachable_radii(twin, "limits", cache=cache)
    print(f"planar3 reach about the CM {a}; with a 4x heavier base {b}")
    assert len(cache) == 2 and b[1] > a[1] + 1e-3
    cache.clear()
    assert len(cache) == 0


def test_goal_beyond_reach():
    with pytest.raises(UnreachableGoalError) as ei:
        load_problem("planar3-reach", {"goal": {"ee_position": [5.0, 0.0]}})
    e = ei.value
    print("beyond reach:", e)
    assert e.code == "UNREACHABLE_GOAL" and e.field == "goal.ee_position"


def test_goal_beyond_reach_free_flying_uses_mount():
    # 2.2 m from the mount at (0.5, 0): beyond the 2.1 m of arm, although < r_max about the CM
    _, rmax = reach_radii(load_problem("planar3-edm").robot_model(), "cm", True)
    assert rmax > 2.2
    with pytest.raises(UnreachableGoalError) as ei:
        load_problem("planar3-edm", {"goal": {"ee_position": [2.7, 0.0]}})
    assert ei.value.field == "goal.ee_position" and "mount" in str(ei.value)


def test_problem_reach_radii_kept_per_problem(monkeypatch):
    """The goal check of the validation and the OMPL seed's workspace region of one request read
    the radii once: kept on the problem, equal to reach_radii; a new problem computes them anew."""
    calls = []

    def counted(robot, about="cm", joint_limits=True):
        calls.append(about)
        return reach_radii(robot, about, joint_limits)
    monkeypatch.setattr(problem_reach, "reach_radii", counted)
    for name, about in (("planar3-reach", "cm"), ("planar3-edm", "mount")):
        calls.clear()
        p = load_problem(name)                       # check_goal_reachable reads them
        assert calls == [about]
        r = p.robot_model()
        region = WorkspaceRegion(p, r, None)
        assert calls == [about]                      # the region reused them
        assert (region.rmin, region.rmax) == reach_radii(r, about, p.limits.joint)
        load_problem(name)
        assert calls == [about, about]               # a new problem: read again
