"""The baseline plans (ffplan.planner.baselines.baseline) of the paper's fuel experiment, on planar3-edm.

Ground truth is pinocchio: the free-floating attitude change of a path is integrated by
ffplan.planner.model.simulate.free_floating (zero-momentum base twist from pinocchio's mass
matrix), independently of the z2 null-space construction.

Two goals are used.  TANGENTIAL_GOAL F = (1.30, 0.90) m is a *tangential* move (the end
effector swings about the system CM); from its start no short path on the
minimum-disturbance surface reaches it (every in-null(z2) path found is several times
longer than the straight line), so there the EDM path costs more fuel than the arbitrary
one.  The paper's experiment is a goal that the surface through I reaches directly;
PAPER_LIKE_GOAL (mostly towards the system CM) is such a goal on the same start, the goal
planar3-edm ships with (the override keeps the test explicit); the paper's claims are
checked there.
"""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.baselines.baseline import arbitrary_plan, edm_plan, path_plan
from ffplan.planner.baselines.edm_path import edm_path
from ffplan.planner.baselines.task import BaselineTask, task_from_problem
from ffplan.planner.model import simulate
from ffplan.planner.model.robot import attitude_distance, get_robot

PROBLEM = "planar3-edm"
PAPER_LIKE_GOAL = {"goal": {"ee_position": [0.69, 0.88]}}
TANGENTIAL_GOAL = {"goal": {"ee_position": [1.30, 0.90]}}
TOL_ATT_EDM = 1e-4        # free-floating attitude change of an EDM path [rad] (brief)
TOL_GOAL = 1e-8           # end-effector error of a baseline at T [m]
ANGULAR_FRACTION_MAX = 0.1   # "mostly translational": angular / total fuel of the EDM path [-]


@pytest.fixture(scope="module")
def paper_task():
    return task_from_problem(PROBLEM, PAPER_LIKE_GOAL)


@pytest.fixture(scope="module")
def shipped_task():
    """The tangential goal."""
    return task_from_problem(PROBLEM, TANGENTIAL_GOAL)


@pytest.fixture(scope="module")
def paper_plans(paper_task):
    return arbitrary_plan(paper_task), edm_plan(paper_task)


def _ff_attitude(robot, plan):
    ff = simulate.free_floating(robot, plan.t, plan.q, plan.qd, plan.base[0], substeps=40)
    return max(attitude_distance(robot, b, plan.base[0]) for b in ff.base)


def test_arbitrary_path_is_a_straight_joint_line(paper_plans, paper_task):
    arb, _ = paper_plans
    q = np.asarray(arb.q)
    d = q[-1] - q[0]
    u = d / np.linalg.norm(d)
    off = q - q[0] - np.outer((q - q[0]) @ u, u)
    assert np.max(np.abs(off)) < 1e-12
    assert arb.metrics["ee_error_m"] < TOL_GOAL
    print(f"\narbitrary: joint path {np.linalg.norm(d):.3f} rad, fuel {arb.metrics['fuel']:.4f}")


def test_edm_free_floating_attitude_is_unchanged(paper_plans, paper_task):
    arb, edm = paper_plans
    r = paper_task.robot
    a_edm, a_arb = _ff_attitude(r, edm), _ff_attitude(r, arb)
    print(f"\nfree-floating attitude change: EDM {a_edm:.2e} rad, arbitrary {a_arb:.3e} rad")
    assert a_edm < TOL_ATT_EDM
    assert a_arb > 100 * TOL_ATT_EDM          # the straight line does disturb the base
    assert edm.metrics["ff_attitude_change_rad"] < TOL_ATT_EDM


def test_edm_beats_arbitrary_mostly_translational(paper_plans):
    arb, edm = paper_plans
    fa, fe = arb.metrics["fuel"], edm.metrics["fuel"]
    frac = edm.metrics["fuel_angular"] / fe
    print(f"\nfuel: arbitrary {fa:.4f} (angular {arb.metrics['fuel_angular']:.4f}), EDM {fe:.4f} "
          f"(angular {edm.metrics['fuel_angular']:.4f} = {100 * frac:.1f} %); "
          f"EDM / arbitrary = {fe / fa:.3f} (paper 0.160 / 0.587 = 0.273)")
    assert fe < fa
    assert frac < ANGULAR_FRACTION_MAX
    assert edm.extra["method"] == "resolved-rate"


def test_shipped_goal_edm_path_is_zero_disturbance(shipped_task):
    """On the shipped (tangential) goal the resolved-rate path leaves the joint limits, the
    fallback is the shortest in-null(z2) path; it must still not disturb the attitude."""
    edm = edm_plan(shipped_task)
    arb = arbitrary_plan(shipped_task)
    a = _ff_attitude(shipped_task.robot, edm)
    print(f"\nshipped goal: EDM ({edm.extra['method']}; {edm.extra.get('fallback')}) path "
          f"{edm.metrics['path_length_rad']:.2f} rad, fuel {edm.metrics['fuel']:.4f}, attitude {a:.2e} rad; "
          f"arbitrary {arb.metrics['path_length_rad']:.2f} rad, fuel {arb.metrics['fuel']:.4f}; "
          f"EDM / arbitrary = {edm.metrics['fuel'] / arb.metrics['fuel']:.3f}")
    assert a < TOL_ATT_EDM
    assert edm.metrics["ee_error_m"] < TOL_GOAL
    assert edm.extra["joint_limits_ok"]
    assert edm.verification["passed"]


def test_baseline_plans_replay(paper_plans):
    for p in paper_plans:
        v = p.verification
        assert v["passed"], v["reasons"]
        assert v["fuel_rel_dev"] < 0.02
        assert p.extra["knot_fidelity_ee_m"] < 1e-6     # Hermite of the knots follows the timed path
        assert p.mode == "free-flying" and np.all(np.asarray(p.base) == np.asarray(p.base)[0])


def test_non_redundant_arm_least_disturbance():
    """planar2: null(z2) is 1-D, the end effector needs 2: the disturbance cannot be zero."""
    r = get_robot("planar2")
    q0 = np.array([0.4, 1.1])
    F = r.ee_position(r.identity_base(), [0.9, 0.7])
    task = BaselineTask(r, q0, F, 2.0)
    path = edm_path(task)
    assert not path.info["redundant"]
    assert "one DOF short" in path.info["note"]
    plan = path_plan(task, path)
    a = _ff_attitude(r, plan)
    print(f"\nplanar2 least-disturbance path: attitude change {a:.3e} rad; {path.info['note']}")
    assert a > 10 * TOL_ATT_EDM
    assert plan.metrics["ee_error_m"] < TOL_GOAL
