"""Dynamic singularities, PDW and PIW (paper Sec. VI-F) against pinocchio's J* and free-floating motion."""
from __future__ import annotations

import re

import numpy as np
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import get_robot, load_robot
from ffplan.planner.analysis.singularity import (
    PIWPath,
    analyze_workspace,
    find_root,
    joint_box,
    merge_intervals,
    piw_path,
    resolved_rate,
    sigma_min,
    singular_set,
    subtract_intervals,
)
from ffplan.planner.analysis.vm import VirtualManipulator

TOL_SINGULAR = 1e-10      # sigma_min(J*) at a refined singular point [m/rad]
TOL_FIXED_Q2 = 1e-9       # |sin q2| on the fixed-base singular set of planar2 [-]
MIN_SHIFT = 0.1           # dynamic singular curve must leave q2 = 0 by at least this [rad]
MARGIN = 0.05             # PDW widening [m]
SIGMA_MARGIN = 0.02       # sigma_min(J*) must stay above this along PIW paths [m/rad]
TOL_REACH = 1e-4          # final end-effector error of resolved-rate motion [m]
TOL_INTERVAL = 1e-6       # PDW interval ends at two grid resolutions [m]
N_GRID = 40               # coarse grid for tests (docs figures use finer ones)


@pytest.fixture(scope="module")
def planar2():
    return get_robot("planar2")


@pytest.fixture(scope="module")
def piw(planar2):
    return analyze_workspace(planar2, margin=MARGIN, n_grid=N_GRID)


def _with_base_mass(robot, mass, tmp_path):
    """Copy of the robot's URDF with the spacecraft mass (and inertia, same plate) scaled."""
    txt = robot.urdf_path.read_text()
    m0 = robot.base_mass
    k = mass / m0
    base = re.search(r'<link name="base">.*?</link>', txt, re.S).group(0)
    new = re.sub(r'<mass value="[^"]+"/>', f'<mass value="{mass}"/>', base)
    new = re.sub(r'(i[xyz]{2})="([^"]+)"', lambda m: f'{m.group(1)}="{float(m.group(2)) * k:.9g}"', new)
    path = tmp_path / f"planar2_m{mass:g}.urdf"
    path.write_text(txt.replace(base, new))
    r = load_robot(path, "planar", "ee", name=f"planar2_m{mass:g}")
    assert abs(r.base_mass - mass) < 1e-12
    return r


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


def test_dynamic_singularities_move_with_base_mass(planar2, tmp_path):
    light = _with_base_mass(planar2, 5.0, tmp_path)
    heavy = _with_base_mass(planar2, 2000.0, tmp_path)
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


def test_pdw_piw_intervals_planar2(planar2, piw):
    d = piw.to_dict()
    print(f"\nplanar2 (margin {MARGIN} m): reachable {d['reachable_m']}, PDW {d['pdw_intervals_m']}, "
          f"PIW {d['piw_intervals_m']}, min sigma(J*) on PIW grid {d['sigma_min_piw']:.4f}")
    lo, hi = piw.reachable
    assert 0 <= lo < hi
    assert piw.pdw_intervals and piw.piw_intervals
    for a, b in piw.piw_intervals:
        assert lo <= a < b <= hi
        for c, e in piw.pdw_intervals:                  # at least `margin` away from the PDW
            assert b <= c - MARGIN + 1e-12 or a >= e + MARGIN - 1e-12
    # every singular radius lies in the PDW; radii of random regular samples in the PIW are regular
    for R in piw.singular.radius:
        assert any(c - 1e-12 <= R <= e + 1e-12 for c, e in piw.pdw_intervals)
    rng = np.random.default_rng(11)
    vm = VirtualManipulator.from_robot(planar2)
    Q = rng.uniform(-np.pi, np.pi, (400, 2))
    inside = [q for q in Q if piw.radius_in_piw(float(vm.radius(q)))]
    assert len(inside) > 50
    assert min(sigma_min(planar2, q) for q in inside) > SIGMA_MARGIN
    # resolution: the interval ends do not depend on the grid (refined along the curves)
    finer = analyze_workspace(planar2, margin=MARGIN, n_grid=2 * N_GRID)
    for u, v in zip(piw.pdw_intervals, finer.pdw_intervals):
        assert max(abs(u[0] - v[0]), abs(u[1] - v[1])) < TOL_INTERVAL
    assert len(piw.pdw_intervals) == len(finer.pdw_intervals)


def test_limits_range_is_a_subset(planar2, piw):
    lim = analyze_workspace(planar2, margin=MARGIN, n_grid=N_GRID, joint_range="limits")
    for a, b in lim.pdw_intervals:
        assert any(c - 1e-9 <= a and b <= e + 1e-9 for c, e in piw.pdw_intervals)
    lo, hi = joint_box(planar2, "limits")
    assert np.all(lim.singular.q >= lo - 1e-12) and np.all(lim.singular.q <= hi + 1e-12)
    print(f"\nplanar2 PDW within the URDF limits: {lim.pdw_intervals}")


def test_in_piw_api(planar2, piw):
    c = piw.com0
    assert np.allclose(c, planar2.com(planar2.identity_base(), np.zeros(2)))
    (a, b) = piw.piw_intervals[-1]
    mid = 0.5 * (a + b)
    p = c[:2] + mid * np.array([np.cos(0.3), np.sin(0.3)])
    assert piw.in_piw(p)
    assert piw.in_piw([p[0], p[1], 5.0])                # planar: z ignored
    assert piw.radius_in_piw(mid) and not piw.radius_in_piw(piw.reachable[1] + 0.1)
    e = piw.pdw_intervals[-1]
    assert not piw.in_piw(c[:2] + 0.5 * (e[0] + e[1]) * np.array([1.0, 0]))
    # another CM: same point is no longer at that radius
    assert piw.in_piw(p + [1.0, 0.0], com=c + [1.0, 0.0, 0.0])
    rng = np.random.default_rng(2)
    P = c[:2] + rng.uniform(-2.2, 2.2, (500, 2))
    many = piw.in_piw_many(P)
    assert np.array_equal(many, [piw.in_piw(x) for x in P])
    assert many.any() and not many.all()
    assert analyze_workspace(planar2, margin=MARGIN, n_grid=N_GRID) is piw      # cached
    with pytest.raises(InvalidRequestError):
        analyze_workspace(planar2, margin=-1.0)
    with pytest.raises(InvalidRequestError):
        analyze_workspace(planar2, rows="diagonal")


def test_interval_algebra():
    assert merge_intervals([(3, 4), (0, 1), (0.5, 2)]) == [(0, 2), (3, 4)]
    assert merge_intervals([(0, 1), (1.05, 2)], gap=0.1) == [(0, 2)]
    assert subtract_intervals((0, 10), [(2, 3), (9, 12)], margin=0.5) == [(0, 1.5), (3.5, 8.5)]
    assert subtract_intervals((0, 1), [(-1, 2)]) == []


def _start_in(piw, robot, vm, k, rng):
    """A random configuration (base at the origin of W) whose R(q) is in PIW interval k."""
    lo, hi = piw.piw_intervals[k]
    Q = rng.uniform(-np.pi, np.pi, (20000, robot.n))
    R = vm.radius(Q)
    ok = np.flatnonzero((R > lo + 0.2 * (hi - lo)) & (R < hi - 0.2 * (hi - lo)))
    return Q[rng.choice(ok)]


def test_piw_points_reachable_by_free_floating_resolved_rate(planar2, piw):
    """Points the PIW test accepts are joined by straight / arc paths inside the PIW without
    sigma_min(J*) dropping below SIGMA_MARGIN (free-floating resolved rate, base from momentum)."""
    rng = np.random.default_rng(20240607)
    vm = VirtualManipulator.from_robot(planar2)
    base0 = planar2.identity_base()
    rows = []
    for trial in range(6):
        k = trial % len(piw.piw_intervals)
        q0 = _start_in(piw, planar2, vm, k, rng)
        com = planar2.com(base0, q0)
        start = planar2.ee_position(base0, q0)
        assert piw.in_piw(start, com=com)
        while True:                                    # a goal the PIW test accepts, same interval
            goal = com[:2] + rng.uniform(-2.1, 2.1, 2)
            if piw.in_piw(goal, com=com) and \
                    piw.piw_component(np.linalg.norm(goal - com[:2])) == k:
                break
        path = piw_path(piw, start, goal, com=com)
        T = max(1.0, path.length / 0.4)
        res = resolved_rate(planar2, base0, q0, path, T=T, steps=int(60 * T))
        R = np.linalg.norm(res.ee - com[:2], axis=1)
        rows.append((k, path.kind, path.length, res.min_sigma, res.final_error))
        assert res.min_sigma > SIGMA_MARGIN
        assert res.final_error < TOL_REACH
        assert all(piw.radius_in_piw(float(x)) for x in R)
        # the CM did not move (momentum conservation of the integration)
        com_end = planar2.com(res.base[-1], res.q[-1])
        assert np.linalg.norm(com_end - com) < 1e-6
    assert {r[1] for r in rows} == {"straight", "arc+radial"} or len(rows) < 2
    print("\nPIW paths (interval, kind, length m, min sigma, final error m):\n"
          + "\n".join(f"  {k} {kind:10s} {L:.3f} {s:.4f} {e:.1e}" for k, kind, L, s, e in rows))


def test_paths_into_the_pdw_can_meet_a_dynamic_singularity(planar2, piw):
    """Contrast (paper Figs. 12-13): radial paths that enter the outer PDW are path dependent:
    some meet a dynamic singularity (sigma_min(J*) ~ 0, tracking fails), some do not."""
    rng = np.random.default_rng(5)
    vm = VirtualManipulator.from_robot(planar2)
    base0 = planar2.identity_base()
    outer = piw.pdw_intervals[-1]
    hit = miss = 0
    for _ in range(6):
        q0 = _start_in(piw, planar2, vm, len(piw.piw_intervals) - 1, rng)
        com = planar2.com(base0, q0)[:2]
        start = planar2.ee_position(base0, q0)
        u = (start - com) / np.linalg.norm(start - com)
        goal = com + u * (outer[1] - 0.1)
        path = PIWPath("straight", com, start, goal, float(np.linalg.norm(goal - start)))
        with np.errstate(all="ignore"):
            res = resolved_rate(planar2, base0, q0, path, T=3.0, steps=150)
        if res.min_sigma < 0.1 * SIGMA_MARGIN:
            hit += 1
        elif res.final_error < TOL_REACH:
            miss += 1
    print(f"\nradial paths into the PDW: {hit} met a dynamic singularity, {miss} did not")
    assert hit >= 1 and miss >= 1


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


# --- the planning PIW: joint limits, independent cross-check, on-disk cache -----------------
TOL_BOX = 1e-12           # singular points may exceed the joint box by this much [rad]
GRID_N = 41               # independent grid per joint over the limits (planar): step 0.148 rad
N_RANDOM_SEEDS = 4000     # spatial robots: uniform samples in the limits instead of a grid
SEED_WINDOW_M = 0.05      # refinement seeds: grid nodes with |R - R*| below this [m] ...
N_SEEDS = 6               # ... the N_SEEDS with the smallest det(J* J*^T)
TOL_CONFIRM = 1e-6        # a PDW radius is confirmed by a refined q in the limits with
                          # sigma_min(J*) (pinocchio) below this [m/rad] ...
TOL_R = 1e-8              # ... and |R(q) - R*| below this [m]
REGULAR_FLOOR = 1e-3      # PIW radii: the refinement must find no sigma_min below this [m/rad]
TOL_SUBSET = 1e-4         # limits PDW within the full-range PDW (continuation step ~0.02 rad) [m]
RADII_PER_INTERVAL = 7    # radii checked per PDW / PIW interval (ends included)


class _Refiner:
    """Independent of ffplan.planner.analysis.singularity's searches: seeds on a grid (or random samples) of the
    limits box evaluated with the CasADi twin's J* and R = |p_E - c| (tests/test_twin.py checks the
    twin against pinocchio), then Ipopt: min det(J* J*^T) s.t. R(q) = R*, q in the limits.  The
    result is judged by pinocchio's sigma_min(J*) (ffplan.planner.model.momentum) and the VM radius."""

    def __init__(self, robot):
        import casadi as ca
        from ffplan.planner.model.twin import get_twin
        self.robot, tw = robot, get_twin(robot)
        self.lo, self.hi = joint_box(robot, "limits")
        n = robot.n
        if n <= 3:
            axes = [np.linspace(self.lo[i], self.hi[i], GRID_N) for i in range(n)]
            Q = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n)
        else:
            Q = np.random.default_rng(3).uniform(self.lo, self.hi, (N_RANDOM_SEEDS, n))
        jf = tw.jstar if robot.planar else tw.jstar_full
        base = robot.identity_base()
        m = 2 if robot.planar else 6
        J = np.array(jf.map(len(Q))(np.tile(base, (len(Q), 1)).T, Q.T)).reshape(m, len(Q), n)
        J = J.transpose(1, 0, 2)
        self.det = np.linalg.det(J @ J.transpose(0, 2, 1))
        E = np.array(tw.ee_rel_cm_local.map(len(Q))(Q.T))
        self.R = np.linalg.norm(E[:2] if robot.planar else E, axis=0)
        self.Q = Q
        q, Rs = ca.SX.sym("q", n), ca.SX.sym("Rs")
        Jq = jf(ca.DM(base), q)
        e = tw.ee_rel_cm_local(q)
        e = e[:2] if robot.planar else e
        self.nlp = ca.nlpsol("x", "ipopt", {"x": q, "p": Rs, "f": ca.det(Jq @ Jq.T),
                                            "g": ca.dot(e, e) - Rs ** 2},
                             {"print_time": 0, "ipopt.print_level": 0, "ipopt.sb": "yes",
                              "ipopt.tol": 1e-16, "ipopt.max_iter": 200,
                              "ipopt.bound_relax_factor": 0.0})      # stay inside the limits
        self.vm = VirtualManipulator.from_robot(robot)

    def min_sigma(self, R_star: float) -> tuple[float, int]:
        """``(smallest pinocchio sigma_min(J*) over the refined configurations in the limits with
        R = R*, how many refinements ended feasible)``."""
        near = np.flatnonzero(np.abs(self.R - R_star) < SEED_WINDOW_M)
        if len(near) < N_SEEDS:
            near = np.argsort(np.abs(self.R - R_star))[:4 * N_SEEDS]
        best, ok = np.inf, 0
        for k in near[np.argsort(self.det[near])][:N_SEEDS]:
            x = np.array(self.nlp(x0=self.Q[k], p=R_star, lbx=self.lo, ubx=self.hi, lbg=0,
                                  ubg=0)["x"]).ravel()
            if (abs(float(self.vm.radius(x)) - R_star) > TOL_R or np.any(x < self.lo - TOL_BOX)
                    or np.any(x > self.hi + TOL_BOX)):
                continue
            ok += 1
            best = min(best, sigma_min(self.robot, x))
        return best, ok


def _check_planning_piw(robot, P):
    """Every PDW radius is confirmed singular inside the limits; no PIW radius is."""
    ref = _Refiner(robot)
    rows = []
    for kind, ivs in (("PDW", P.pdw_intervals), ("PIW", P.piw_intervals)):
        for a, b in ivs:
            for R_star in np.linspace(a, b, RADII_PER_INTERVAL):
                s, ok = ref.min_sigma(float(R_star))
                rows.append((kind, float(R_star), s, ok))
    print("\n" + "\n".join(f"  {k} R = {R:.4f} m: min sigma_min {s:.2e} ({ok} feasible)"
                           for k, R, s, ok in rows))
    for kind, R, s, ok in rows:
        if kind == "PDW":
            assert s < TOL_CONFIRM, f"PDW radius {R:.4f} m not singular within the limits: {s:.2e}"
        else:
            assert ok > 0 and s > REGULAR_FLOOR, f"PIW radius {R:.4f} m: sigma_min {s:.2e}"
    return rows


@pytest.mark.parametrize("name", ["planar3", "planar2"])
def test_planning_piw_singular_points_inside_the_limits_and_no_spurious_shells(name):
    """Issue 3: with joint_range="limits" no singular point lies outside the URDF limits (planar3
    had 19 of 424 at |q| up to 13 rad, giving false PDW shells at 0.497, 0.508, 0.612 m ...), and
    the planning PIW's shells are confirmed by an independent refinement inside the limits."""
    from ffplan.planner.analysis.singularity import PLANNING_MARGIN_M, planning_piw
    r = get_robot(name)
    P = planning_piw(r)
    assert P.joint_range == "limits" and P.margin == PLANNING_MARGIN_M
    lo, hi = joint_box(r, "limits")
    q = P.singular.q
    assert len(q) > 0
    assert np.all(q >= lo - TOL_BOX) and np.all(q <= hi + TOL_BOX), \
        f"{int(np.sum(np.any((q < lo - TOL_BOX) | (q > hi + TOL_BOX), axis=1)))} points outside"
    idx = np.unique(np.linspace(0, len(q) - 1, 25).astype(int))
    assert max(sigma_min(r, q[i]) for i in idx) < TOL_CONFIRM
    # no degenerate one-point shells (the symptom of points from a seed polished out of the box)
    assert all(b - a > 1e-3 for a, b in P.pdw_intervals), P.pdw_intervals
    full = planning_piw(r, problem_limits=False)
    assert full.joint_range == "full"
    for a, b in P.pdw_intervals:                       # the limits box is inside the full one
        assert any(c - TOL_SUBSET <= a and b <= e + TOL_SUBSET for c, e in full.pdw_intervals)
    print(f"\n{name} planning PIW (limits, margin {P.margin} m): PDW {P.pdw_intervals}, PIW "
          f"{P.piw_intervals}; full range: PDW {full.pdw_intervals}, PIW {full.piw_intervals}")
    _check_planning_piw(r, P)


def test_spatial_sweep_inside_the_limits_finds_the_small_radii():
    """spatial6 within the limits: the radius sweep stays in the box and finds a singular
    configuration at every tested radius (the damped projection alone missed R < 0.175 m with
    these samples, R < 0.33 m with the planning analysis' 4000: a false PIW)."""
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


_CHILD = r"""
import json, sys, time
import ffplan.planner.analysis.singularity as sg
from ffplan.planner.model.robot import get_robot
calls = []
_orig = sg._analyze
def _counted(*a, **k):
    calls.append(1)
    return _orig(*a, **k)
sg._analyze = _counted
r = get_robot(sys.argv[1])
t = time.perf_counter()
w = sg.planning_piw(r, True)
dt = time.perf_counter() - t
print(json.dumps({"t": dt, "computed": len(calls), "reach": w.reachable, "pdw": w.pdw_intervals,
                  "piw": w.piw_intervals, "n_singular": len(w.singular.q)}))
"""


def test_disk_cache_across_processes(tmp_path):
    """A fresh process finds the PIW of the first one on disk: nothing recomputed, same numbers."""
    import json
    import os
    import subprocess
    import sys
    env = dict(os.environ, FFPLAN_CACHE_DIR=str(tmp_path))
    out = []
    for _ in range(2):
        p = subprocess.run([sys.executable, "-c", _CHILD, "planar2"], env=env, capture_output=True,
                           text=True, timeout=300)
        assert p.returncode == 0, p.stderr
        out.append(json.loads(p.stdout.strip().splitlines()[-1]))
    cold, warm = out
    print(f"\nplanar2 planning PIW: cold process {cold['t']:.3f} s, second process {warm['t']:.4f} s")
    assert cold["computed"] == 1 and warm["computed"] == 0
    for k in ("reach", "pdw", "piw", "n_singular"):
        assert warm[k] == cold[k], k                   # bit-identical (JSON floats round-trip)
    assert warm["t"] < 0.2 * cold["t"]
    assert len(list((tmp_path / "piw").glob("*.json"))) == 1


def _corruptions(text):
    import json
    d = json.loads(text)
    stale = json.loads(text)
    stale["key_material"]["version"] = -1
    iv = json.loads(text)
    iv["result"]["piw_intervals"][0][1] += 0.1
    pt = json.loads(text)                              # a regular configuration as "singular"
    pt["result"]["singular"]["q"][0] = [0.4, 1.3]
    pt["result"]["singular"]["radius"][0] = float(
        VirtualManipulator.from_robot(get_robot("planar2")).radius(np.array([0.4, 1.3])))
    other = json.loads(text)
    other["key"] = "0" * 64
    assert d["schema"] == "ffplan/piw-cache@1"
    return {"truncated": text[: len(text) // 2], "empty": "", "binary": "\x00\xff garbage",
            "json list": "[1, 2, 3]", "stale key material": json.dumps(stale),
            "tampered interval": json.dumps(iv), "regular point": json.dumps(pt),
            "other key": json.dumps(other)}


def test_corrupt_or_stale_cache_file_is_recomputed(tmp_path, monkeypatch, caplog):
    import json
    import logging
    import ffplan.planner.analysis.singularity as sg
    monkeypatch.setenv("FFPLAN_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(sg, "_CACHE", {})
    calls = []
    orig = sg._analyze
    monkeypatch.setattr(sg, "_analyze", lambda *a, **k: calls.append(1) or orig(*a, **k))
    r = get_robot("planar2")
    ref = analyze_workspace(r, MARGIN, n_grid=24)
    assert len(calls) == 1
    (path,) = list((tmp_path / "piw").glob("*.json"))
    good = path.read_text()
    sg._CACHE.clear()
    assert analyze_workspace(r, MARGIN, n_grid=24).piw_intervals == ref.piw_intervals
    assert len(calls) == 1                              # a hit
    caplog.set_level(logging.DEBUG, logger="ffplan.planner.analysis.singularity")
    for what, bad in _corruptions(good).items():
        path.write_text(bad)
        sg._CACHE.clear()
        caplog.clear()
        n0 = len(calls)
        res = analyze_workspace(r, MARGIN, n_grid=24)
        assert len(calls) == n0 + 1, f"{what}: trusted"
        assert (res.pdw_intervals, res.piw_intervals, res.reachable) == \
            (ref.pdw_intervals, ref.piw_intervals, ref.reachable), what
        assert any("rejected" in m for m in caplog.messages), what
        assert json.loads(path.read_text())["key"] == json.loads(good)["key"]    # rewritten
    print(f"\n{len(_corruptions(good))} corrupt / stale cache files recomputed and rewritten")


def test_cache_key_is_the_urdf_content_and_an_unwritable_cache_is_skipped(tmp_path, monkeypatch):
    import shutil
    import ffplan.planner.analysis.singularity as sg
    monkeypatch.setenv("FFPLAN_CACHE_DIR", str(tmp_path / "c"))
    monkeypatch.setattr(sg, "_CACHE", {})
    calls = []
    orig = sg._analyze
    monkeypatch.setattr(sg, "_analyze", lambda *a, **k: calls.append(1) or orig(*a, **k))
    r = get_robot("planar2")
    a = analyze_workspace(r, MARGIN, n_grid=24)
    copy = tmp_path / "copy.urdf"
    shutil.copy(r.urdf_path, copy)                      # same content, other path and name
    b = analyze_workspace(load_robot(copy, "planar", "ee", name="copy"), MARGIN, n_grid=24)
    assert len(calls) == 1 and b.piw_intervals == a.piw_intervals and b.robot_name == "copy"
    light = _with_base_mass(r, 5.0, tmp_path)           # other content: recomputed, other PDW
    c = analyze_workspace(light, MARGIN, n_grid=24)
    assert len(calls) == 2 and c.pdw_intervals != a.pdw_intervals
    analyze_workspace(r, MARGIN, n_grid=24, seed=1)     # every argument is in the key (here unused
    assert len(calls) == 3                              # by the grid method, still a new entry)
    (tmp_path / "file").write_text("not a folder")
    monkeypatch.setenv("FFPLAN_CACHE_DIR", str(tmp_path / "file"))
    sg._CACHE.clear()
    d = analyze_workspace(r, MARGIN, n_grid=24)        # cache folder cannot be made: computed
    assert len(calls) == 4 and d.piw_intervals == a.piw_intervals
