"""What every seed shares (ffplan.planner.planning.seed_trajectory): timing, replay, checks."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ffplan.planner.model.simulate import free_floating
from ffplan.planner.planning import seed_trajectory as st
from ffplan.planner.planning.seed_trajectory import (
    REPLAY_TOL,
    SIGMA_FLOOR,
    check_samples,
    rate_ratio,
    replay_knots,
    seed_margin,
    time_joint_path,
    timed_joint_path,
)
from ffplan.planner.problem.loading import load_problem

REF_SUBSTEPS = 200        # RK4 steps per interval of the fine reference replay
TOL_REF = 2 * REPLAY_TOL  # the seed's error-controlled replay vs that reference [m, rad]


@pytest.fixture(scope="module")
def reach():
    return load_problem("planar3-reach")


def test_time_joint_path_rest_to_rest_and_replayed(reach):
    r = reach.robot_model()
    q0 = np.array(reach.start.q, dtype=float)
    q1 = q0 + np.array([0.3, -0.2, 0.1])
    s = time_joint_path(reach, r, np.vstack([q0, q1]))
    assert np.allclose(s.q[0], q0) and np.allclose(s.q[-1], q1)
    assert not s.qd[0].any() and not s.qd[-1].any()
    assert s.path_length == pytest.approx(np.linalg.norm(q1 - q0))
    ff = free_floating(r, s.t, s.q, s.qd, reach.start.base, substeps=REF_SUBSTEPS)
    assert np.abs(ff.base - s.base).max() < TOL_REF and np.abs(ff.ee - s.ee).max() < TOL_REF
    quick = time_joint_path(reach, r, np.vstack([q0, q1]), substeps=6)
    assert np.abs(quick.base - s.base).max() < 1e-6           # a coarser replay, same motion


def test_a_looser_replay_tolerance_takes_fewer_steps_and_keeps_it(reach, monkeypatch):
    """``replay_knots(tol=...)``: the knots' base within that tolerance of a fine reference (the
    error estimate's slack allowed) in fewer RK4 steps than at REPLAY_TOL, on a joint path with
    corners (minimum-jerk along three segments); the check samples are the same either way."""
    r = reach.robot_model()
    q0 = np.array(reach.start.q, dtype=float)
    corners = np.array([[0.6, -0.5, 0.4], [-0.4, 0.6, -0.5], [0.5, 0.3, 0.6]])
    s = time_joint_path(reach, r, np.vstack([q0, q0 + corners]))
    ff = free_floating(r, s.t, s.q, s.qd, reach.start.base, substeps=REF_SUBSTEPS)
    steps = []
    motion = st.zero_momentum_motion

    def counted(*a, **k):                 # one integration per call, its steps noted
        m = motion(*a, **k)
        steps.append(m.substeps)
        return m

    monkeypatch.setattr(st, "zero_momentum_motion", counted)
    tight = replay_knots(reach, r, s.t, s.q, s.qd)
    loose_tol = 20 * REPLAY_TOL
    loose = replay_knots(reach, r, s.t, s.q, s.qd, tol=loose_tol)
    assert steps[1] < steps[0]
    np.testing.assert_array_equal(loose.q, tight.q)
    assert np.abs(ff.base - loose.knot_base).max() < 2 * loose_tol
    assert np.abs(ff.base - tight.knot_base).max() < TOL_REF
    np.testing.assert_array_equal(tight.knot_base, s.base)


def test_check_samples_names_the_first_failure(reach):
    r = reach.robot_model()
    q0 = np.array(reach.start.q, dtype=float)
    margin = seed_margin(reach)
    assert margin == max(reach.solver.sigma_margin, SIGMA_FLOOR)
    inside = time_joint_path(reach, r, np.vstack([q0, q0 + [0.2, 0.1, -0.1]]))
    rep = replay_knots(reach, r, inside.t, inside.q, inside.qd)
    assert len(rep.t) == 4 * (len(inside.t) - 1) + 1 and np.allclose(rep.knot_base, inside.base)
    ok = check_samples(reach, r, rep, None, margin)
    assert ok.ok and ok.index is None and ok.checks["in_piw"] is None
    inside.record(ok)
    assert inside.status == "ok" and inside.min_sigma == ok.checks["min_sigma"]
    past = q0.copy()
    past[0] = r.upper[0] + 0.3
    out = time_joint_path(reach, r, np.vstack([q0, past]))
    bad = check_samples(reach, r, replay_knots(reach, r, out.t, out.q, out.qd), None, margin)
    assert not bad.ok and "joint limit" in bad.reason and bad.index > 0
    narrow = check_samples(reach, r, rep, (0.0, 1e-3), margin)
    assert not narrow.ok and narrow.index == 0 and "outside the PIW band" in narrow.reason
    out.record(bad)
    assert out.status == "unchecked"
    slow = dataclasses.replace(reach.limits, rate=np.full(r.n, 1e3))
    assert rate_ratio(dataclasses.replace(reach, limits=slow), inside.qd) < rate_ratio(reach, inside.qd)


def test_timed_joint_path_is_time_joint_path_with_its_replay(reach):
    """``timed_joint_path``: the seed of ``time_joint_path`` to the bit and the replay of its
    knots, whose check samples ``check_samples`` reads."""
    r = reach.robot_model()
    q0 = np.array(reach.start.q, dtype=float)
    Q = np.vstack([q0, q0 + [0.2, 0.1, -0.1]])
    s, rep = timed_joint_path(reach, r, Q)
    ref = time_joint_path(reach, r, Q)
    for k in ("t", "q", "qd", "base", "ee", "path"):
        np.testing.assert_array_equal(getattr(s, k), getattr(ref, k))
    again = replay_knots(reach, r, s.t, s.q, s.qd)
    for k in ("knot_base", "knot_ee", "t", "q", "base"):
        np.testing.assert_array_equal(getattr(rep, k), getattr(again, k))
