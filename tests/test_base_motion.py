"""The vectorised, error-controlled zero-momentum base motion (ffplan.planner.model.base_motion)
against a fine reference: pinocchio's per-step RK4 (simulate.free_floating) with many steps."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.model import base_motion as bm
from ffplan.planner.model import simulate
from ffplan.planner.model.batch import base_twists
from ffplan.planner.model.robot import attitude_distance, get_robot

REF_SUBSTEPS = 400        # RK4 steps per knot interval of the reference (its error ~1e-15)
SAME_TOL = 1e-13          # the vectorised RK4 vs simulate.integrate_base on one grid (rounding) [m, rad]
ESTIMATE_SLACK = 3.0      # the true error is at most this times Richardson's estimate
TOLS = (1e-6, 1e-8, 1e-10)  # requested accuracies [m, rad]


def _motion(robot, rng, N=20, T=2.0):
    """A rest-to-rest minimum-jerk joint motion between two random configurations."""
    t = np.linspace(0.0, T, N + 1)
    q0, q1 = robot.random_q(rng, margin=0.5), robot.random_q(rng, margin=0.5)
    s = t / T
    q = q0 + np.outer(10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5, q1 - q0)
    qd = np.outer((30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T, q1 - q0)
    return t, q, qd


def _error(robot, a, b) -> float:
    nlin = 2 if robot.planar else 3
    pos = np.abs(a[:, :nlin] - b[:, :nlin]).max()
    return max(pos, max(attitude_distance(robot, x, y) for x, y in zip(a, b)))


@pytest.fixture(scope="module", params=["planar3", "spatial7"])
def case(request):
    robot = get_robot(request.param)
    rng = np.random.default_rng(3)
    t, q, qd = _motion(robot, rng)
    b0 = robot.random_base(rng)
    ref = simulate.free_floating(robot, t, q, qd, b0, substeps=REF_SUBSTEPS).base
    return robot, t, q, qd, b0, ref


def _halved(grid):
    """``grid`` [s] with the midpoint of every step added (written out here). Shape (2 M - 1,)."""
    out = np.empty(2 * len(grid) - 1)
    out[::2], out[1::2] = grid, 0.5 * (grid[:-1] + grid[1:])
    return out


def test_vectorised_rk4_is_integrate_base(case):
    robot, t, q, qd, b0, _ = case
    grid = bm.refined_grid(t, 3)
    stages = _halved(grid)
    qq, qqd, _ = simulate.hermite(t, q, qd, stages)
    vb = base_twists(robot, qq, qqd)
    fast = bm.integrate_twists(robot, b0, np.diff(grid), vb[::2], vb[1::2])
    slow = simulate.integrate_base(robot, b0, np.diff(grid), vb[::2], vb[1::2])
    np.testing.assert_allclose(fast, slow, rtol=0, atol=SAME_TOL)


@pytest.mark.parametrize("tol", TOLS)
def test_error_control_meets_the_requested_accuracy(case, tol):
    robot, t, q, qd, b0, ref = case
    m = bm.zero_momentum_motion(robot, t, q, qd, b0, tol=tol)
    true = _error(robot, m.at(t), ref)
    assert m.error <= tol
    assert true <= ESTIMATE_SLACK * max(m.error, 1e-14), (true, m.error)
    assert true <= ESTIMATE_SLACK * tol


def test_tighter_tolerances_take_more_steps(case):
    robot, t, q, qd, b0, _ = case
    steps = [bm.zero_momentum_motion(robot, t, q, qd, b0, tol=tol).substeps for tol in TOLS]
    assert steps == sorted(steps) and steps[-1] > steps[0]


def test_output_times_are_on_the_grid(case):
    robot, t, q, qd, b0, _ = case
    tt = np.array([0.0, 0.33, 1.0, 1.71, 2.0])
    m = bm.zero_momentum_motion(robot, t, q, qd, b0, t_out=tt, tol=1e-9)
    assert all(np.min(np.abs(m.t - x)) == 0.0 for x in tt)
    # the times are points of the reference's grid (2 s / (20 x 400) steps)
    ref = simulate.free_floating(robot, t, q, qd, b0, substeps=REF_SUBSTEPS, t_out=tt)
    np.testing.assert_allclose(ref.t, tt, rtol=0, atol=1e-12)
    assert _error(robot, m.at(tt), ref.base) < ESTIMATE_SLACK * 1e-9


def _from_scratch(robot, t, q, qd, b0, grid):
    """RK4 on ``grid`` and its halved grid with every twist from pinocchio (no reuse):
    ``(poses at grid, error estimate)``."""
    fine = _halved(grid)
    stages = _halved(fine)
    qq, qqd, _ = simulate.hermite(t, q, qd, stages)
    vb = base_twists(robot, qq, qqd)
    b_fine = bm.integrate_twists(robot, b0, np.diff(fine), vb[::2], vb[1::2])
    b_coarse = bm.integrate_twists(robot, b0, np.diff(grid), vb[::4], vb[2::4])
    nlin = 2 if robot.planar else 3
    est = max(np.abs(b_fine[::2, :nlin] - b_coarse[:, :nlin]).max(),
              max(attitude_distance(robot, x, y) for x, y in zip(b_fine[::2], b_coarse))) / bm.RICHARDSON
    return b_fine[::2], est


def test_a_doubled_grid_reuses_the_twists_to_the_bit(case):
    """After doublings (the grid halved, the coarser level's twists and halved-step result
    reused) the result is the one computed from scratch on the final grid."""
    robot, t, q, qd, b0, _ = case
    m = bm.zero_momentum_motion(robot, t, q, qd, b0, tol=TOLS[-1])
    assert m.substeps >= 8                                   # at least two doublings
    base, est = _from_scratch(robot, t, q, qd, b0, m.t)
    np.testing.assert_array_equal(m.base, base)
    assert m.error == pytest.approx(est, rel=1e-9, abs=1e-18)
    np.testing.assert_allclose(m.t, bm.refined_grid(t, m.substeps // 2), rtol=0, atol=1e-15)


def test_a_doubled_grid_asks_pinocchio_only_for_its_new_stages(case, monkeypatch):
    """Each doubling (no output times) evaluates the twists at the new stage times only, the
    midpoints between the last level's: 4 N, then 4 N, 8 N, ... samples."""
    robot, t, q, qd, b0, _ = case
    asked = []
    twists = bm.base_twists
    monkeypatch.setattr(bm, "base_twists", lambda r, Q, QD: asked.append(len(Q)) or twists(r, Q, QD))
    m = bm.zero_momentum_motion(robot, t, q, qd, b0, tol=TOLS[-1])
    N, levels = len(t) - 1, int(np.log2(m.substeps))
    assert levels >= 3
    assert asked == [4 * N + 1] + [4 * N * 2 ** k for k in range(levels - 1)]


def test_even_times_are_the_first_stage_times(case):
    """``even_times(t, 4)``: the stage times of the first level, to the bit; other counts the
    evenly spaced times."""
    robot, t, q, qd, b0, _ = case
    stages = np.empty(4 * (len(t) - 1) + 1)
    fine = np.empty(2 * len(t) - 1)
    fine[::2], fine[1::2] = t, 0.5 * (t[:-1] + t[1:])
    stages[::2], stages[1::2] = fine, 0.5 * (fine[:-1] + fine[1:])
    np.testing.assert_array_equal(bm.even_times(t, 4), stages)
    for k in (1, 3, 4, 8, 10):
        np.testing.assert_allclose(bm.even_times(t, k), np.linspace(t[0], t[-1], k * (len(t) - 1) + 1),
                                   rtol=0, atol=1e-14)


def test_given_states_at_the_first_stage_times_are_used(case, monkeypatch):
    """Joint states given at the first level's stage times (a seed's check samples) replace
    its interpolation, with the same result to the bit; states at other times are not used."""
    robot, t, q, qd, b0, _ = case
    plain = bm.zero_momentum_motion(robot, t, q, qd, b0, tol=TOLS[1])
    tt = bm.even_times(t, 4)
    qs, qds, _ = simulate.hermite(t, q, qd, tt)
    asked = []
    interpolate = bm.hermite
    monkeypatch.setattr(bm, "hermite", lambda *a: asked.append(len(a[3])) or interpolate(*a))
    given = bm.zero_momentum_motion(robot, t, q, qd, b0, tol=TOLS[1], states=(tt, qs, qds))
    np.testing.assert_array_equal(given.base, plain.base)
    assert given.substeps == plain.substeps >= 4             # a second level was needed
    assert len(tt) not in asked and len(asked) == int(np.log2(plain.substeps)) - 1
    asked.clear()
    other = bm.zero_momentum_motion(robot, t, q, qd, b0, tol=TOLS[1], states=(tt[::2], qs[::2], qds[::2]))
    np.testing.assert_array_equal(other.base, plain.base)
    assert asked[0] == len(tt)                               # the first level interpolated


def test_poses_at_grid_times_are_the_grid_rows(case):
    """``at`` returns the grid's rows at its grid times: every m-th (the knots), any subset,
    and times within SNAP_REL of a grid point; each call a new array."""
    robot, t, q, qd, b0, _ = case
    m = bm.zero_momentum_motion(robot, t, q, qd, b0, tol=TOLS[1])
    step = (len(m.t) - 1) // (len(t) - 1)
    assert step >= 2
    knots = m.at(t)
    np.testing.assert_array_equal(knots, m.base[::step])
    knots[0] += 1.0
    assert not np.array_equal(m.at(t), knots)               # a copy, not a view of the grid
    idx = np.array([0, 3, 4, 11, len(m.t) - 1])
    np.testing.assert_array_equal(m.at(m.t[idx]), m.base[idx])
    np.testing.assert_array_equal(m.at(m.t[idx] + 0.1 * bm.SNAP_REL), m.base[idx])


def test_the_quaternion_composition_is_qmul_step_by_step():
    """``_composed`` (Python floats): each step the numpy product ``_qmul`` normalised, to the
    bit, on seeded 96-step sequences; and pinocchio's quaternion products to rounding."""
    rng = np.random.default_rng(21)
    for _ in range(20):
        q0 = rng.normal(size=4)
        q0 /= np.linalg.norm(q0)
        phi = np.column_stack([rng.normal(scale=0.05, size=(96, 3)), np.ones(96)])
        phi /= np.linalg.norm(phi, axis=1, keepdims=True)
        ref = np.empty((97, 4))
        ref[0] = q0
        for k in range(96):
            ref[k + 1] = bm._qmul(ref[k], phi[k])
            ref[k + 1] /= np.linalg.norm(ref[k + 1])
        got = bm._composed(q0, phi)
        np.testing.assert_array_equal(got, ref)
        p = pin.Quaternion(q0[3], *q0[:3])
        for k in range(96):
            p = p * pin.Quaternion(phi[k, 3], *phi[k, :3])
            p.normalize()
        np.testing.assert_allclose(got[-1], p.coeffs(), rtol=0, atol=SAME_TOL)
