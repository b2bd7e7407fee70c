"""The plan's reference motion on the control grid (ffplan.planner.sim.reference)."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import get_robot
from ffplan.planner.sim import reference as ex
from ffplan.planner.sim.joint_plans import joint_plan, quintic_knots

TOL_REF_BASE = 1e-6       # reference base (RK4 at dt) vs simulate.free_floating at the knots [m, rad]


@pytest.fixture(scope="module")
def quintic_plan():
    robot = get_robot("planar3")
    t, q, qd = quintic_knots([0.3, 0.8, 0.6], [-0.4, 1.4, -0.5], 2.0, 20)
    return joint_plan(robot, t, q, qd)


def test_reference_base_matches_free_floating_replay(quintic_plan):
    """PlanReference: base = simulate.free_floating at the knots, no jets needed, tau = H* qdd + c*."""
    robot = get_robot("planar3")
    ref = ex.PlanReference(robot, quintic_plan, 1e-3, 2.0)
    idx = [int(round(t / 1e-3)) for t in quintic_plan.t]
    dev = np.max(np.abs(ref.base[idx] - quintic_plan.base))
    assert dev < TOL_REF_BASE
    assert np.max(np.abs(ref.wrench)) < 1e-9 * max(1.0, np.max(np.abs(ref.tau)))
    for i in (0, 700, 1333, 2000):
        q, qd, qdd = ref.qfull[i][4:], ref.v[i][3:], ref.a[i][3:]
        want = mo.reduced_inertia(robot, q) @ qdd + mo.reduced_bias(robot, q, qd)
        assert np.max(np.abs(ref.tau[i] - want)) < 1e-9


def test_reference_between_grid_points_and_after_the_plan(quintic_plan):
    robot = get_robot("planar3")
    ref = ex.PlanReference(robot, quintic_plan, 1e-3, 2.5)
    qf, v, a = ref(0.5)
    assert np.array_equal(qf, ref.qfull[500]) and ref.index(0.5) == 500
    qm, vm, _ = ref(0.5005)
    assert np.allclose(vm, 0.5 * (ref.v[500] + ref.v[501]))
    assert np.allclose(qm[4:], 0.5 * (ref.qfull[500][4:] + ref.qfull[501][4:]))
    _, v_end, a_end = ref(2.4)                        # after the plan: at rest
    assert not v_end.any() and not a_end.any()
    held = joint_plan(robot, quintic_plan.t, quintic_plan.q, quintic_plan.qd, mode="free-flying")
    ref_h = ex.PlanReference(robot, held, 1e-3, 2.0)
    assert np.all(ref_h.base == ref_h.base[0]) and np.abs(ref_h.wrench).max() > 1e-3   # jets needed


def test_a_grid_time_rounded_just_before_a_knot_holds_the_next_intervals_acceleration():
    """T = 3 s, N = 30: the grid time 2900 x 1e-3 rounds 4e-16 s before the knot 2.9 s; the
    acceleration held over the step [2.9, 2.901) s must be the last interval's (else a plan that
    brakes hard in it ends 1e-4 m off its goal when flown)."""
    robot = get_robot("planar3")
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 3.0, 31)
    q = np.cumsum(rng.uniform(-0.05, 0.05, size=(31, 3)), axis=0) + 0.5
    qd = rng.uniform(-0.5, 0.5, size=(31, 3))
    qd[0] = qd[-1] = 0.0
    plan = joint_plan(robot, t, q, qd)
    dt = 1e-3
    ref = ex.PlanReference(robot, plan, dt, 3.0)
    h = t[1] - t[0]
    for k in range(30):
        i = int(round(t[k] / dt))
        # the Hermite acceleration at the start of interval k: (6 (q1 - q0) - 2 h (2 qd0 + qd1)) / h^2
        want = (6 * (q[k + 1] - q[k]) - 2 * h * (2 * qd[k] + qd[k + 1])) / h ** 2
        assert np.allclose(ref.a[i][3:], want, rtol=1e-9, atol=1e-9), (k, ref.t[i] - t[k])
