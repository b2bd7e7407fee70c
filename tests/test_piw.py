"""PDW and PIW (paper Sec. VI-F): the analysis of ffplan.planner.analysis.piw against pinocchio.

The planning PIW's shells are confirmed by an independent refinement (CasADi twin + Ipopt,
judged by pinocchio's sigma_min): every PDW radius has a singular configuration inside the
limits, no PIW radius has one.
"""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.analysis.jacobians import joint_box
from ffplan.planner.analysis.piw import PLANNING_MARGIN_M, analyze_workspace, piw_band, planning_piw
from ffplan.planner.analysis.piw_cache import PIWCache
from ffplan.planner.analysis.vm import VirtualManipulator
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.momentum import sigma_min
from ffplan.planner.model.robot import get_robot
from ffplan.planner.problem.loading import load_problem

MARGIN = 0.05             # PDW widening [m]
SIGMA_MARGIN = 0.02       # sigma_min(J*) of regular samples in the PIW stays above this [m/rad]
TOL_INTERVAL = 1e-6       # PDW interval ends at two grid resolutions [m]
N_GRID = 40               # coarse grid for tests (docs figures use finer ones)


@pytest.fixture(scope="module")
def planar2():
    return get_robot("planar2")


@pytest.fixture(scope="module")
def piw(planar2):
    return analyze_workspace(planar2, margin=MARGIN, n_grid=N_GRID)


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


# --- the planning PIW: joint limits, independent cross-check ------------------------------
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
    """With joint_range="limits" no singular point lies outside the URDF limits (points outside
    would give false PDW shells), and the planning PIW's shells are confirmed by an independent
    refinement inside the limits."""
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


def test_piw_band_of_problems():
    """The band holds the start and goal radii about the CM; none for free-flying problems or a
    goal in the PDW (planar2-pdw), with the reason."""
    p = load_problem("planar3-reach")
    band, why = piw_band(p)
    if band is not None:
        r = p.robot_model()
        R0 = mo.ee_cm_distance(r, p.start.q)
        Rg = float(np.linalg.norm(np.asarray(p.goal.ee_position) - p.start_com()[:2]))
        assert band[0] <= R0 <= band[1] and band[0] <= Rg <= band[1], (band, R0, Rg)
        assert any(tuple(iv) == band for iv in planning_piw(r, p.limits.joint).piw_intervals)
    print(f"\nplanar3-reach: band {band} ({why})")
    band, why = piw_band(load_problem("planar3-edm"))
    assert band is None and "free-flying" in why
    band, why = piw_band(load_problem("planar2-pdw"))
    assert band is None and "not in" in why


def test_piw_band_kept_per_problem_and_cache(tmp_path):
    """A request's set-up, seed order and seeds ask for the band of one problem: the analysis is
    looked up once per problem and cache; a newly loaded problem (another goal) looks it up
    again, and its band is the PIW interval holding its start and goal radii (pinocchio's CM)."""
    cache = PIWCache(tmp_path / "piw", shipped=True)     # empty folder: the shipped analysis
    p = load_problem("planar3-reach")
    first = piw_band(p, cache=cache)
    lookups = dict(cache.stats)
    assert sum(lookups.values()) == 1
    assert piw_band(p, cache=cache) == first and cache.stats == lookups   # kept on the problem
    assert piw_band(p) == first                                           # another cache: same band
    r = p.robot_model()
    intervals = planning_piw(r, p.limits.joint, cache=cache).piw_intervals
    lookups = dict(cache.stats)
    g = np.asarray(p.goal.ee_position) + np.array([0.05, -0.03])
    q = load_problem("planar3-reach", {"goal": {"ee_position": g.tolist()}})
    band, _ = piw_band(q, cache=cache)
    assert cache.stats["memory"] == lookups["memory"] + 1                 # a new problem: a new lookup
    c = r.com(q.start.base, q.start.q)[:2]
    R0, Rg = mo.ee_cm_distance(r, q.start.q), float(np.linalg.norm(g - c))
    holding = [iv for iv in intervals if iv[0] <= R0 <= iv[1] and iv[0] <= Rg <= iv[1]]
    assert band == (tuple(float(x) for x in holding[0]) if holding else None), (band, R0, Rg)
