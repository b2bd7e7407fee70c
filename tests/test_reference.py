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
