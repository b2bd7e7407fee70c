"""The seeds' face (ffplan.planner.planning.seed): make_seed, the straight seed and its IK; every
claim re-checked from the knots (tests/seed_util.py)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ffplan.planner.planning import seed_trajectory
from ffplan.planner.planning.seed import IK_TOL_M, SeedError, ik_goal, make_seed, ompl_seed, straight_seed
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


PINNED_GOAL = [0.26094282196003954, 2.3871782326351232e-05]   # planar3-reach: restarts end pinned at the limits


def _ik_without_early_stop(problem, q_init, restarts=20, max_iter=200, tol=1e-9):
    """ik_goal's damped least squares run for all its iterations (the loop before the stop at
    a fixed point), for comparison: a copy of its step, to be changed with it (a changed step
    in ik_goal alone makes the comparison fail). Returns ``(q, residual)`` of every restart."""
    from ffplan.planner.model import momentum as mo
    robot = problem.robot_model()
    rng = np.random.default_rng(problem.solver.seed)
    target = (robot.base_rotation(problem.start.base)[:2, :2].T
              @ (np.asarray(problem.goal.ee_position) - problem.start_com()[:2]))
    f = (lambda q: mo.ee_cm_vector(robot, q) - target)
    out = []
    for r in range(restarts + 1):
        q = np.array(q_init, dtype=float) if r == 0 else rng.uniform(robot.lower, robot.upper)
        for _ in range(max_iter):
            e = f(q)
            if np.linalg.norm(e) < tol:
                break
            J = np.array([(f(q + 1e-7 * ei) - e) / 1e-7 for ei in np.eye(robot.n)]).T
            q = np.clip(q - J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(2), e), robot.lower, robot.upper)
        out.append((q, float(np.linalg.norm(f(q)))))
    return out


def test_ik_stops_a_restart_pinned_at_the_limits(monkeypatch):
    """A restart whose clipped step leaves q unchanged is at a fixed point: stopping there gives,
    to the bit, what the full iteration count gives (every restart's end compared through the
    restart ik_goal picks), with far fewer residual evaluations."""
    from ffplan.planner.model import momentum as mo
    p = load_problem("planar3-reach", {"goal": {"ee_position": PINNED_GOAL}})
    robot = p.robot_model()
    q_init = np.random.default_rng(p.solver.seed).uniform(robot.lower, robot.upper)   # pinned: all restarts run
    ref = _ik_without_early_stop(p, q_init)
    pinned = [res for _, res in ref if res > IK_TOL_M]
    assert len(pinned) >= 5                                   # the case is exercised
    calls = []
    real = mo.ee_cm_vector
    monkeypatch.setattr(mo, "ee_cm_vector", lambda robot, q: calls.append(1) or real(robot, q))
    q, res = ik_goal(p, q_init=q_init, rng=np.random.default_rng(p.solver.seed))   # computed, not kept
    sig = [mo.sigma_min(robot, qq) if rr <= IK_TOL_M else -np.inf for qq, rr in ref]
    score = [float(np.linalg.norm(qq - q_init)) - 0.5 * s for (qq, _), s in zip(ref, sig)]
    best = int(np.argmin([s if rr <= IK_TOL_M else np.inf for s, (_, rr) in zip(score, ref)]))
    assert q.tobytes() == ref[best][0].tobytes() and res == ref[best][1]
    full = (robot.n + 1) * 200 * len(pinned)                  # the pinned restarts alone, run to the end
    assert len(calls) < full / 10


def test_ik_goal_is_kept_for_the_same_goal(monkeypatch):
    """Without an rng the solution is kept: the same request (or the diagnosis' re-plan at
    another duration) gets it again without an evaluation, to the bit; another goal or seed is
    solved; an rng given is used (the same seeded restarts: the same solution)."""
    from ffplan.planner.model import momentum as mo
    over = {"goal": {"ee_position": PINNED_GOAL}, "solver": {"seed": 4321}}    # a key no other test uses
    p = load_problem("planar3-reach", over)
    q0, r0 = ik_goal(p)
    calls = []
    real = mo.ee_cm_vector
    monkeypatch.setattr(mo, "ee_cm_vector", lambda robot, q: calls.append(1) or real(robot, q))
    longer = load_problem("planar3-reach", {**over, "horizon": {"duration": 1.5 * p.horizon.duration}})
    for prob in (p, longer):
        q, r = ik_goal(prob)
        assert not calls and q.tobytes() == q0.tobytes() and r == r0
        q[:] = 0.0                                    # the caller's copy
    assert ik_goal(p)[0].tobytes() == q0.tobytes()
    q, r = ik_goal(p, rng=np.random.default_rng(4321))
    assert calls and q.tobytes() == q0.tobytes() and r == r0
    n = len(calls)
    ik_goal(load_problem("planar3-reach", {**over, "solver": {"seed": 4322}}))
    assert len(calls) > n


def test_the_straight_seed_replays_its_knots_once(reach, monkeypatch):
    """The straight seed's base, ee and checks come from one replay of its knots (the seed's
    own and the check's samples), not two."""
    calls = []
    replay = seed_trajectory.replay_knots
    monkeypatch.setattr(seed_trajectory, "replay_knots", lambda *a, **k: calls.append(len(a[2])) or replay(*a, **k))
    s = straight_seed(reach)
    assert calls == [reach.horizon.intervals + 1]
    rep = replay(reach, reach.robot_model(), s.t, s.q, s.qd)
    np.testing.assert_array_equal(s.base, rep.knot_base)
    assert s.checks["samples"] == len(rep.t) and s.min_sigma > 0
