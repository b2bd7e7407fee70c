"""The seeds' face (ffplan.planner.planning.seed): make_seed, the straight seed and its IK; every
claim re-checked from the knots (tests/seed_util.py)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ffplan.planner.planning.seed import SeedError, ik_goal, make_seed, ompl_seed, straight_seed
from ffplan.planner.problem.loading import load_problem
from seed_util import TOL_IK_M, TOL_SEED_EE_M, verify


@pytest.fixture(scope="module")
def reach():
    return load_problem("planar3-reach")


def test_free_flying_straight_seed():
    p = load_problem("planar3-edm")
    st = straight_seed(p)
    verify(p, st, piw=False)
    assert st.ee_error(p.goal.ee_position) < TOL_IK_M
    assert np.allclose(st.base, p.start.base)
    assert st.planner_name == "straight" and st.rng_seed is None


def test_straight_seed_misses_under_free_floating(reach):
    """The straight joint line to the IK solution (base attitude at its start value) ends away
    from the goal: the base turns during the motion (Sec. VI-F)."""
    st = straight_seed(reach)
    s = ompl_seed(reach)
    e_st, e_om = st.ee_error(reach.goal.ee_position), s.ee_error(reach.goal.ee_position)
    dth = abs(st.base[-1, 2] - reach.start.base[2])
    print(f"planar3-reach: straight seed misses by {e_st:.4f} m (base turned {dth:.4f} rad), "
          f"OMPL seed by {e_om:.2e} m")
    assert e_st > 10 * TOL_SEED_EE_M and dth > 1e-3 and e_om < TOL_SEED_EE_M


def test_make_seed_falls_back_to_the_straight_seed(reach):
    g = reach.goal.ee_position
    # ten overlapping discs on a circle of 0.12 m about the goal: the goal itself is clear
    # (0.06 m > the 0.04 m ee clearance) but no path gets in
    ring = [{"type": "sphere", "center": (g + 0.12 * np.array([np.cos(a), np.sin(a)])).tolist(),
             "radius": 0.06} for a in np.linspace(0, 2 * np.pi, 10, endpoint=False)]
    p = load_problem("planar3-reach", {"obstacles": ring})
    s = make_seed(p, time_limit_s=0.3)
    assert s.status == "fallback" and s.planner_name == "straight" and "OMPL seed failed" in s.message
    straight = make_seed(load_problem("planar3-reach", {"solver": {"initial_guess": "straight"}}))
    assert straight.planner_name == "straight" and straight.status in ("ok", "unchecked")


def test_ik_goal_puts_the_end_effector_on_the_goal():
    """Free-flying: the base held, the IK end point is on the goal; an unreachable goal is a
    typed error."""
    p = load_problem("planar3-edm")
    r = p.robot_model()
    q, res = ik_goal(p)
    assert res < TOL_IK_M and np.linalg.norm(r.ee_position(p.start.base, q) - p.goal.ee_position) < TOL_IK_M
    assert np.all(q >= r.lower) and np.all(q <= r.upper)
    far = dataclasses.replace(p, goal=dataclasses.replace(p.goal, ee_position=np.array([20.0, 0.0])))
    with pytest.raises(SeedError) as ei:
        ik_goal(far, restarts=2)
    assert ei.value.field == "goal.ee_position"
