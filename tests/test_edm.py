"""Enhanced Disturbance Map (Sec. V-A): zero-disturbance lines and the singular-value prediction,
checked by integrating the base attitude with simulate.free_floating (pinocchio)."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.model import simulate
from ffplan.planner.analysis.edm import (
    disturbance_svd,
    edm_grid,
    edm_line,
    edm_lines,
    integrate_field,
    line_trajectory,
    max_disturbance,
    min_disturbance_surface,
    null_direction,
    null_frame,
)
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import attitude_distance, get_robot

TOL_LINE = 1e-6          # attitude change along a minimum-disturbance path [rad]
TOL_FIRST_ORDER = 2e-3   # |ratio - 1| of the orthogonal step at the smallest step
EPS = (1e-1, 3e-2, 1e-2, 3e-3)   # orthogonal joint steps [rad]


def _attitude_change(robot, t, q, qd, substeps=4):
    base0 = robot.identity_base()
    res = simulate.free_floating(robot, t, q, qd, base0, substeps=substeps)
    return max(attitude_distance(robot, base0, b) for b in res.base), res


def test_null_direction_is_the_null_space_of_z2():
    r = get_robot("planar2")
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = r.random_q(rng)
        n = null_direction(r, q)
        g = mo.edm_matrix(r, q)[0]
        assert abs(np.linalg.norm(n) - 1) < 1e-14 and abs(g @ n) < 1e-14
        assert abs(max_disturbance(r, q) - np.linalg.norm(g)) < 1e-14
    G = edm_grid(r, n_grid=9)
    assert G.sigma.shape == (9, 9) and np.all(G.sigma > 0)


@pytest.mark.parametrize("q0", [(0.5, 1.0), (-1.2, -0.4), (2.0, 2.5)])
def test_motion_along_a_planar2_line_does_not_turn_the_base(q0):
    r = get_robot("planar2")
    ln = edm_line(r, q0, length=1.5, step=0.02)
    assert ln.s[-1] - ln.s[0] > 1.0          # a real motion (not cut at once by the limits)
    t, q, qd = line_trajectory(ln.s, ln.q, ln.tangent, speed=0.5)
    dth, res = _attitude_change(r, t, q, qd)
    moved = np.max(np.linalg.norm(res.ee - res.ee[0], axis=1))
    print(f"\nplanar2 line through {q0}: {ln.s[-1] - ln.s[0]:.2f} rad long, end effector moved "
          f"{moved:.3f} m, max attitude change {dth:.2e} rad; sigma_max {ln.sigma.min():.3f}.."
          f"{ln.sigma.max():.3f}")
    assert moved > 0.1
    assert dth < TOL_LINE


@pytest.mark.parametrize("name", ["planar2", "planar3", "spatial6"])
def test_orthogonal_motion_matches_the_singular_value(name):
    """A straight step eps along the top right-singular vector of z2 turns the base by
    sigma_max * eps to first order: the ratio tends to 1 as eps shrinks."""
    r = get_robot(name)
    rng = np.random.default_rng(4)
    q0 = r.random_q(rng, margin=0.5)
    U, S, Vt = disturbance_svd(r, q0)
    v = Vt[0]
    ratios = []
    for eps in EPS:
        dth, _ = _attitude_change(r, [0.0, 1.0], [q0, q0 + eps * v], [eps * v, eps * v], substeps=20)
        ratios.append(dth / (S[0] * eps))
    err = np.abs(np.array(ratios) - 1)
    print(f"\n{name}: sigma_max = {S[0]:.4f} rad/rad, ratio attitude/(sigma eps) at eps {EPS}: "
          + ", ".join(f"{x:.6f}" for x in ratios))
    assert err[-1] < TOL_FIRST_ORDER
    assert err[-1] < err[0] or err[0] < 1e-6         # first order: the error shrinks with eps


def test_planar3_surface_paths_are_disturbance_free():
    """Mesh points of the planar3 minimum-disturbance surface are reached from q0 along the spine
    then a rib with no attitude change (and the order matters: the distribution is not integrable)."""
    r = get_robot("planar3")
    q0 = np.array([0.3, 0.8, -0.6])
    surf = min_disturbance_surface(r, q0, half_spine=0.8, half_rib=0.8, n_spine=5, n_rib=5)
    assert surf.valid.all()
    i, j = 4, 0                                  # spine end, rib start (far corner)
    fa = lambda q: null_frame(r, q, surf.ref_axis)[0]      # noqa: E731
    fb = lambda q: null_frame(r, q, surf.ref_axis)[1]      # noqa: E731
    s1, q1, t1 = integrate_field(fa, q0, surf.spine_s[i], 0.02, r.lower, r.upper)
    s2, q2, t2 = integrate_field(fb, q1[-1], surf.rib_s[j], 0.02, r.lower, r.upper)
    assert np.abs(q2[-1] - surf.q[i, j]).max() < 0.05          # same construction, finer steps
    # spine, then rib: two legs simulated in turn, the base chained (rib_s < 0: backwards along n_b)
    t, q, qd = line_trajectory(np.abs(s1), q1, np.sign(surf.spine_s[i]) * t1, speed=0.5)
    dth1, res1 = _attitude_change(r, t, q, qd)
    t, q, qd = line_trajectory(np.abs(s2), q2, np.sign(surf.rib_s[j]) * t2, speed=0.5)
    res2 = simulate.free_floating(r, t, q, qd, res1.base[-1], substeps=4)
    dth = max(dth1, max(attitude_distance(r, r.identity_base(), b) for b in res2.base))
    s = np.array([abs(s1[-1]) + abs(s2[-1])])
    moved = np.max(np.linalg.norm(np.vstack([res1.ee, res2.ee]) - res1.ee[0], axis=1))
    # the null distribution is not integrable: rib first, then spine, ends elsewhere
    _, p1, _ = integrate_field(fb, q0, surf.rib_s[j], 0.02, r.lower, r.upper)
    _, p2, _ = integrate_field(fa, p1[-1], surf.spine_s[i], 0.02, r.lower, r.upper)
    gap = float(np.linalg.norm(p2[-1] - q2[-1]))
    print(f"\nplanar3 surface: spine+rib path {s[-1]:.2f} rad, end effector moved {moved:.3f} m, "
          f"attitude change {dth:.2e} rad; rib+spine ends {gap:.3f} rad away (non-integrable); "
          f"sigma_max on the mesh {surf.sigma.min():.3f}..{surf.sigma.max():.3f}")
    assert moved > 0.1
    assert dth < TOL_LINE
    assert gap > 1e-3


def test_edm_lines_cover_the_plane_and_bad_robot():
    r = get_robot("planar2")
    lines = edm_lines(r, n_seeds=4, step=0.05, max_length=3.0)
    assert len(lines) >= 2
    for ln in lines:
        g = np.array([mo.edm_matrix(r, q)[0] for q in ln.q[::10]])
        assert np.max(np.abs(np.einsum("ij,ij->i", g, ln.tangent[::10]))) < 1e-12
    with pytest.raises(InvalidRequestError):
        edm_line(get_robot("planar3"), [0, 0, 0])
    with pytest.raises(InvalidRequestError):
        min_disturbance_surface(r, [0, 0])
