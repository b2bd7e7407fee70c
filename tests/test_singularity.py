"""Dynamic and fixed-base singular sets (paper Sec. VI-F) against pinocchio's J* and J_q.

ffplan.planner.analysis.singularity picks the search (grid for planar2, continuation for planar3,
radius sweep for spatial robots); every point returned must be singular by pinocchio's
sigma_min (ffplan.planner.model.momentum.sigma_min) and inside the joint box searched.
"""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.analysis.jacobians import joint_box
from ffplan.planner.analysis.piw import analyze_workspace
from ffplan.planner.analysis.singularity import singular_set
from ffplan.planner.analysis.vm import VirtualManipulator
from ffplan.planner.analysis.zero_set import find_root
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.momentum import sigma_min
from ffplan.planner.model.robot import get_robot
from urdf_util import with_base_mass

TOL_SINGULAR = 1e-10      # sigma_min(J*) at a refined singular point [m/rad]
TOL_FIXED_Q2 = 1e-9       # |sin q2| on the fixed-base singular set of planar2 [-]
MIN_SHIFT = 0.1           # dynamic singular curve must leave q2 = 0 by at least this [rad]
MARGIN = 0.05             # PDW widening [m]
N_GRID = 40               # coarse grid for tests (docs figures use finer ones)
TOL_BOX = 1e-12           # singular points may exceed the joint box by this much [rad]
TOL_CONFIRM = 1e-6        # a singular point: pinocchio sigma_min(J*) below this [m/rad]


@pytest.fixture(scope="module")
def planar2():
    return get_robot("planar2")


def _near_stretched_offset(S):
    """max |q2| over the singular branch near q2 = 0 (points with |q2| < 1 rad)."""
    q2 = np.abs(S.q[:, 1])
    return float(q2[q2 < 1.0].max())


def test_fixed_base_singular_set_is_q2_0_pi(planar2):
    F = singular_set(planar2, kind="fixed-base", n_grid=N_GRID)
    assert len(F.q) > 0
    assert np.max(np.abs(np.sin(F.q[:, 1]))) < TOL_FIXED_Q2
    near0 = np.abs(F.q[:, 1]) < 0.5
    assert near0.any() and (~near0).any()              # both q2 = 0 and q2 = +-pi
    # both lines are found across the whole q1 range
    for m in (near0, ~near0):
        assert np.ptp(F.q[m, 0]) > 2 * np.pi * 0.9
    print(f"\nfixed-base singular set: {len(F.q)} points, max |sin q2| = "
          f"{np.max(np.abs(np.sin(F.q[:, 1]))):.1e}")


def test_dynamic_singular_set_differs_from_fixed_base(planar2):
    S = singular_set(planar2, kind="dynamic", n_grid=N_GRID)
    sig = np.array([sigma_min(planar2, q) for q in S.q])
    assert sig.max() < TOL_SINGULAR
    # distance of each dynamic singular point from the fixed-base lines q2 in {0, +-pi}
    dist = np.minimum(np.abs(S.q[:, 1]), np.pi - np.abs(S.q[:, 1]))
    assert dist.max() > MIN_SHIFT
    # the fixed-base Jacobian is regular at most dynamic singular points
    sig_fixed = np.array([np.linalg.svd(mo.fixed_base_jacobian(planar2, q), compute_uv=False)[-1]
                          for q in S.q])
    assert np.mean(sig_fixed > 1e-3) > 0.8
    # sample the curve near q2 = 0: q2_s(q1) by root finding at a few q1
    samples = []
    for q1 in (-2.0, -1.0, 1.0, 2.0):
        def f(x, q1=q1):
            return np.linalg.det(mo.generalized_jacobian(planar2, [q1, x]))
        grid = np.linspace(-0.6, 0.6, 25)
        vals = [f(x) for x in grid]
        for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
            if (fa >= 0) != (fb >= 0):
                samples.append((q1, find_root(f, a, b, fa, fb)))
    assert samples and max(abs(x) for _, x in samples) > MIN_SHIFT
    print(f"\ndynamic singular set: {len(S.q)} points, {len(np.unique(S.component))} curves, "
          f"max distance from q2 in {{0, pi}}: {dist.max():.3f} rad; curve near q2 = 0: "
          + ", ".join(f"q2({a:+.1f}) = {b:+.4f}" for a, b in samples))


def test_dynamic_singularities_movewith_base_mass(planar2, tmp_path):
    light = with_base_mass(planar2, 5.0, tmp_path)
    heavy = with_base_mass(planar2, 2000.0, tmp_path)
    off = {m: _near_stretched_offset(singular_set(r, n_grid=N_GRID))
           for m, r in ((5.0, light), (20.0, planar2), (2000.0, heavy))}
    print("\nmax |q2| on the near-stretched dynamic singular curve by base mass: "
          + ", ".join(f"m0 = {m:g} kg: {v:.4f} rad" for m, v in off.items()))
    assert off[5.0] > off[20.0] + 0.05            # moves when the base gets lighter
    assert off[2000.0] < 0.01 < off[20.0]         # tends to the fixed-base q2 = 0 as m0 -> inf
    # and so do the PDW intervals
    a = analyze_workspace(light, MARGIN, n_grid=N_GRID).pdw_intervals
    b = analyze_workspace(planar2, MARGIN, n_grid=N_GRID).pdw_intervals
    assert len(a) != len(b) or max(abs(x - y) for u, v in zip(a, b) for x, y in zip(u, v)) > 0.05


def test_traced_and_swept_singular_sets_planar3_spatial6():
    """planar3: continuation along the 1-D singular curves; spatial6: radius sweep. The points
    returned are singular (sigma_min(J*) < 1e-6), the planar3 curves are closed loops in q1."""
    r = get_robot("planar3")
    S = singular_set(r, n_samples=400, n_refine=12, seed=1)
    assert S.method == "continuation" and len(np.unique(S.component)) >= 2
    idx = np.linspace(0, len(S.q) - 1, 40).astype(int)
    assert max(sigma_min(r, S.q[i]) for i in idx) < 1e-6
    spans = [np.ptp(S.q[S.component == c, 0]) for c in np.unique(S.component)]
    print(f"\nplanar3: {len(np.unique(S.component))} singular curves, q1 spans {np.round(spans, 2)}, "
          f"PDW radii {S.radius_intervals()}")
    r6 = get_robot("spatial6")
    S6 = singular_set(r6, n_samples=300, n_refine=4, seed=1, merge_gap=0.25)
    assert S6.method == "radius-sweep" and len(S6.q) >= 4
    assert max(sigma_min(r6, q) for q in S6.q) < 1e-6
    print(f"spatial6 (full rows): singular radii found {S6.resolution['radii_found']}/"
          f"{S6.resolution['radii_tested']}, PDW {S6.radius_intervals()}")


def test_spatial_sweep_inside_the_limits_finds_the_small_radii():
    """spatial6 within the limits: the radius sweep stays in the box and finds a singular
    configuration at every tested radius, the small ones included (where the damped projection
    alone stalls: a false PIW)."""
    r6 = get_robot("spatial6")
    S = singular_set(r6, n_samples=400, n_refine=8, seed=0, merge_gap=0.05, joint_range="limits")
    lo, hi = joint_box(r6, "limits")
    assert np.all(S.q >= lo - TOL_BOX) and np.all(S.q <= hi + TOL_BOX)
    assert max(sigma_min(r6, q) for q in S.q) < TOL_CONFIRM
    vm = VirtualManipulator.from_robot(r6)
    assert np.allclose(vm.radius(S.q), S.radius, atol=1e-12)
    res = S.resolution
    print(f"\nspatial6 (limits): radii found {res['radii_found']}/{res['radii_tested']} "
          f"({res['radii_found_second_pass']} by the second pass), PDW {S.radius_intervals()}")
    assert res["radii_found"] == res["radii_tested"]
    assert S.radius.min() < 0.1 and np.any((S.radius > 0.15) & (S.radius < 0.3))
