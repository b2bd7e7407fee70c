"""ffplan.planner.planning.rate_law: the compiled seed tracking against the Python reference
(ffplan.planner.planning.seed_tracking.track_path) on seeded generated paths."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ffplan.planner.model.base_motion import zero_momentum_motion
from ffplan.planner.model.body import body_segments, closest_points
from ffplan.planner.model.geometry import arm_segments, segment_distance
from ffplan.planner.model.momentum import sigma_min, task_jacobian
from ffplan.planner.model.resolved_rate import tracking_rate
from ffplan.planner.model.twin import get_twin
from ffplan.planner.ocp import compiled
from ffplan.planner.ocp.segment_distance import box_sq
from ffplan.planner.ocp.structure import obstacle_parameters
from ffplan.planner.planning.path_timing import Polyline
from ffplan.planner.planning import seed_tracking as ST
from ffplan.planner.planning.rate_law import (
    DIST_TINY,
    SIGMA_NULL_RANGE,
    SIGMA_TINY,
    SOFTMIN_SQUARINGS,
    TrackingLaw,
    body_cost_sx,
    box_sq_centred,
    sigma_3rows,
    soft_neg_log_sigma,
    supported,
    track_path_compiled,
)
from ffplan.planner.planning.seed_tracking import (
    BODY_INFLUENCE_M,
    BODY_WEIGHT,
    K_NULL,
    K_TRACK,
    Kinematics,
    body_cost,
    body_gradient,
    null_gradient,
    singularity_damping,
    track_path,
)
from ffplan.planner.planning.seed_trajectory import seed_margin
from ffplan.planner.problem.loading import load_problem

TOL_SAME_RAD = 1e-9      # same law, same steps, no finite differences involved [rad]
TOL_FD_RAD = 1e-3        # the reference's finite-difference / sampled-distance null gradient [rad]
PATHS = 6                # seeded paths per problem
PUSH_M = 1e-3           # the box term moves the link at least this much farther [m]
REACH_M = 0.35           # waypoints drawn this far about the start's end effector [m]


def _paths(pr, seed: int, k: int = PATHS):
    """Seeded polylines from the start's end effector through 1-2 random waypoints."""
    r = pr.robot_model()
    x0 = r.ee_position(pr.start.base, pr.start.q)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(k):
        P = [x0] + [x0 + rng.uniform(-REACH_M, REACH_M, size=2) for _ in range(rng.integers(1, 3))]
        out.append(Polyline(np.vstack(P)))
    return out


def _compare(pr, path, margin):
    r = pr.robot_model()
    a = track_path(pr, r, path, margin)
    b = track_path_compiled(pr, r, path, margin)
    assert a.aborted == b.aborted and a.q.shape == b.q.shape and a.substeps == b.substeps
    assert a.t_end == pytest.approx(b.t_end, abs=1e-12)
    return a, b


@pytest.mark.parametrize("name", ["planar3-reach", "planar3-edm", "planar2-pdw"])
def test_same_motion_as_the_reference_without_finite_differences(name):
    """Free-floating (planar3-reach), free-flying (planar3-edm), non-redundant (planar2): a
    margin far below sigma_min keeps the reference's finite-difference terms off."""
    pr = load_problem(name)
    worst, aborted = 0.0, 0
    for path in _paths(pr, seed=11):
        a, b = _compare(pr, path, margin=1e-6)
        worst = max(worst, float(np.abs(a.q - b.q).max()), float(np.abs(a.qd - b.qd).max()) * 1e-2)
        assert np.abs(a.x_end - b.x_end).max() < 1e-9
        aborted += a.aborted
    print(f"\n{name}: {PATHS} paths, {aborted} aborted by both, max |dq| {worst:.1e} rad")
    assert worst < TOL_SAME_RAD


@pytest.mark.parametrize("kind", ["sphere", "capsule"])
def test_null_space_terms_agree_with_the_reference_to_its_differencing(kind):
    """Obstacle and singularity terms of the null-space cost (planar3-obstacle with a larger
    obstacle of each type, margins where the -log sigma term is on).  Boxes are not compared:
    the reference differences a distance sampled along the link, whose steps make its gradient
    noise (test_a_box_pushes_the_links_away)."""
    pr = load_problem("planar3-obstacle")
    o = pr.obstacles[0]
    extra = {"sphere": {"radius": 0.12}, "capsule": {"radius": 0.08, "half_axis": [0.1, 0.05]},
             "box": {"half_extents": [0.1, 0.08]}}[kind]
    pr = load_problem("planar3-obstacle", {"obstacles": [{"type": kind, "center": o.center.tolist(),
                                                           **extra}]})
    r = pr.robot_model()
    x0, xg = r.ee_position(pr.start.base, pr.start.q), pr.goal.ee_position
    mid = 0.5 * (x0 + xg) + np.array([0.05, 0.02])
    worst = 0.0
    for margin in (seed_margin(pr), 0.3):
        a, b = _compare(pr, Polyline(np.vstack([x0, mid, xg])), margin)
        worst = max(worst, float(np.abs(a.q - b.q).max()))
    print(f"\n{kind}: max |dq| compiled vs reference {worst:.1e} rad")
    assert worst < TOL_FD_RAD


def test_abort_at_the_same_node_as_the_reference():
    """Stretching the arm towards its reach lowers sigma_min: with a margin 3x the smallest
    sigma_min of the undamped motion (below the start's), sigma_min drops below half the
    margin on the way, and both stop at the same knot node."""
    pr = load_problem("planar3-reach")
    r = pr.robot_model()
    x0 = r.ee_position(pr.start.base, pr.start.q)
    far = Polyline(np.vstack([x0, x0 + 3.0 * (x0 - pr.start_com()[:2])]))
    free = track_path(pr, r, far, 1e-6)
    margin = 3.0 * min(sigma_min(r, q) for q in free.q)
    assert sigma_min(r, pr.start.q) > 0.5 * margin          # not at the first node
    a, b = _compare(pr, far, margin)
    print(f"\naborted at t = {a.t_end:.3f} s of {pr.horizon.duration:.3f} s (both)")
    assert a.aborted and b.aborted and 0 < a.t_end < pr.horizon.duration
    assert np.abs(a.q - b.q).max() < TOL_FD_RAD


def _min_distance(pr, tr, obstacle) -> float:
    """Smallest link-obstacle distance over a tracking's nodes [m]: the base from an independent
    zero-momentum replay, the links from pinocchio, the distance sampled every 2 mm."""
    r = pr.robot_model()
    t = np.linspace(0, tr.t_end, len(tr.q))
    B = zero_momentum_motion(r, t, tr.q, tr.qd, np.asarray(pr.start.base), tol=1e-8).at(t)
    return min(segment_distance(obstacle, a, b, 0.002) for q, base in zip(tr.q, B)
               for a, b in arm_segments(r, base, q))


@pytest.mark.parametrize("link", [1, 2])
def test_a_box_pushes_the_links_away(link):
    """A box on link ``link`` of the obstacle-free motion at mid-path: with the box's null-space
    term the link passes farther from it than without."""
    free = load_problem("planar3-obstacle", {"obstacles": []})
    r = free.robot_model()
    x0 = r.ee_position(free.start.base, free.start.q)
    path = Polyline(np.vstack([x0, free.goal.ee_position]))
    a = track_path_compiled(free, r, path, seed_margin(free))
    k = len(a.q) // 2
    t = np.linspace(0, a.t_end, len(a.q))
    base = zero_momentum_motion(r, t, a.q, a.qd, np.asarray(free.start.base), tol=1e-8).at(t)[k]
    c = arm_segments(r, base, a.q[k])[link].mean(axis=0)
    pr = load_problem("planar3-obstacle", {"obstacles": [{"type": "box", "center": c.tolist(),
                                                            "half_extents": [0.03, 0.03]}]})
    b = track_path_compiled(pr, r, path, seed_margin(pr))
    without, with_term = _min_distance(pr, a, pr.obstacles[0]), _min_distance(pr, b, pr.obstacles[0])
    print(f"\nlink {link}: min distance to the box {without:.4f} m without its term, {with_term:.4f} m with")
    assert not b.aborted and with_term > without + PUSH_M


def test_supported_robots():
    assert supported(load_problem("planar3-reach").robot_model())
    assert supported(load_problem("spatial7-reach").robot_model())
    assert supported(load_problem("spatial6-reach").robot_model())


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on this machine")
def test_the_step_is_compiled_in_the_background_in_the_default_mode(tmp_path, monkeypatch):
    """FFPLAN_JIT=auto, no library on disk: the seed's step is evaluated by CasADi's VM (no
    plan waits for gcc) while both levels compile in the background; then the best level is
    used, and the integrated nodes are the VM's to rounding."""
    monkeypatch.setenv("FFPLAN_JIT_DIR", str(tmp_path))
    monkeypatch.setenv("FFPLAN_JIT", "auto")
    compiled.set_mode(None)
    p = load_problem("planar3-reach")
    law = TrackingLaw(p.robot_model(), True, ())
    vm, level = law.evaluated_step()
    assert level == "vm" and vm is law.step and len(compiled.pending()) >= 1
    assert compiled.wait_pending(600.0)
    best, level2 = law.evaluated_step()
    assert level2 == " ".join(compiled.LEVELS[-1]) and best is not law.step
    x0 = np.concatenate([np.asarray(p.start.q), np.asarray(p.start.base)])
    ref = np.tile([0.5, 0.5, 0.1, 0.0, 0.5, 0.5, 0.1, 0.0], (1, 1)).T
    par = np.array([0.01, 0.05, 1.0])
    a, b = (np.asarray(f(x0, ref, par)[0]).ravel() for f in (vm, best))
    assert np.abs(a - b).max() <= 1e-12


# ---------------------------------------------------------------- spatial robots

SPATIAL_REACH_M = 0.3     # spatial waypoints drawn this far about the start's end effector [m]
SPATIAL_PATHS = 3         # seeded paths per spatial problem
REFERENCE_FD_STEP = 1e-8  # the reference's null-gradient differences in the rate comparison [rad]
TOL_RATE_REL = 1e-5       # compiled rate vs the reference's (its forward differences), relative
TOL_SOFTMIN = 1e-12       # rounding of the surrogate's bounds [-]
SOFTMIN_GAP = 1.2         # the gradient is compared where sigma_2 / sigma_min exceeds this [-]
TOL_SOFTMIN_GRAD_REL = 1e-5   # surrogate vs central differences of -log sigma_min (weights gap^-128)
TOL_BOX_SQ_M2 = 1e-12     # the box distances: rounding [m^2]
TOL_BODY_GRAD = 1e-6      # AD against the analytic body gradient and central differences [m^2/rad]
FD_H = 1e-6               # central-difference step [rad]
TOL_SIGMA3_ABS = 1e-9     # sigma_3rows against prescribed singular values [m/rad]


def _spatial_paths(pr, seed: int, k: int = SPATIAL_PATHS):
    r = pr.robot_model()
    x0 = r.ee_position(pr.start.base, pr.start.q)
    rng = np.random.default_rng(seed)
    return [Polyline(np.vstack([x0] + [x0 + rng.uniform(-SPATIAL_REACH_M, SPATIAL_REACH_M, size=3)
                                       for _ in range(rng.integers(1, 3))])) for _ in range(k)]


@pytest.mark.parametrize("name, near_body", [("spatial7-reach", True), ("spatial6-reach", False),
                                             ("spatial7-fuel", True)])
def test_spatial_same_motion_as_the_reference_with_the_body_term(name, near_body):
    """Free-floating 7 and 6 joints, free-flying 7 (spatial7-fuel), body margin on: at the seed's
    margin the -log sigma term is off along the whole motion (checked), so both laws are the
    same law (the body gradient analytic in the reference, AD here) and move the same.
    ``near_body``: a link enters the body term's influence on some path (spatial6's stay
    beyond it)."""
    pr = load_problem(name)
    r = pr.robot_model()
    m = seed_margin(pr)
    body_on = 0
    for path in _spatial_paths(pr, seed=5):
        a, b = _compare(pr, path, m)
        sig = min(sigma_min(r, q, free_floating=pr.free_floating) for q in a.q)
        assert sig > SIGMA_NULL_RANGE * m and not a.aborted
        body_on += int(np.any(body_cost(r, a.q, pr.limits.body_clearance_m + BODY_INFLUENCE_M) > 0))
        assert np.abs(a.q - b.q).max() < TOL_SAME_RAD and np.abs(a.x_end - b.x_end).max() < TOL_SAME_RAD
    assert body_on >= 1 or not near_body


def _reference_rate(pr, r, q, base, xr, xdr, margin):
    kin = Kinematics(pr, r)
    k = kin.at(q, base)
    g = null_gradient(pr, r, q, base, margin, 1.0, sigma0=k["sigma_sing"])
    return tracking_rate(k["J"], xdr, xr - k["x"], K_TRACK, damping=singularity_damping(k["sigma"], margin),
                         null_rate=-K_NULL * g, full_rank=True), k


@pytest.mark.parametrize("name", ["spatial7-reach", "spatial6-reach"])
def test_spatial_rate_with_the_sigma_term_and_an_obstacle_agrees_with_the_reference(name, monkeypatch):
    """The rate at seeded configurations and tilted bases, with a margin that turns the -log sigma
    term on (every other one above sigma_min of the position rows: damped) and a sphere near the
    forearm: the compiled rate against the reference's, to its forward differences.  (Along a
    whole motion the two drift apart in the null space, as the reference does with another
    FD_STEP: the term is switched on and off by a threshold.)  The reference differences with
    REFERENCE_FD_STEP (its default's truncation error, ~1e-3 of the rate here, would hide the
    comparison).  Compared where sigma_2 > SOFTMIN_GAP sigma_min of the singularity rows: closer,
    the surrogate's gradient averages the two (test_the_surrogate_brackets...)."""
    monkeypatch.setattr(ST, "FD_STEP", REFERENCE_FD_STEP)
    pr0 = load_problem(name)
    r = pr0.robot_model()
    rng = np.random.default_rng(7)
    damped = compared = 0
    for i in range(12):
        q = np.clip(pr0.start.q + rng.normal(scale=0.3, size=r.n), r.lower, r.upper)
        base = np.concatenate([rng.normal(scale=0.05, size=3), rng.normal(scale=0.1, size=3), [1.0]])
        base[3:] /= np.linalg.norm(base[3:])
        seg = arm_segments(r, base, q)[r.n - 3]
        c = seg.mean(axis=0) + np.array([0.0, 0.0, 0.08])
        pr = load_problem(name, {"obstacles": [{"type": "sphere", "center": c.tolist(), "radius": 0.03}]})
        margin = (0.8 if i % 2 else 1.2) * sigma_min(r, q, free_floating=True, rows="position")
        xr, xdr = r.ee_position(base, q) + rng.normal(scale=0.01, size=3), rng.normal(scale=0.1, size=3)
        ref, k = _reference_rate(pr, r, q, base, xr, xdr, margin)
        assert k["sigma_sing"] < SIGMA_NULL_RANGE * margin
        law = TrackingLaw(r, True, ("sphere",), True)
        par = np.concatenate([[0.0, margin, 1.0, pr.limits.body_clearance_m + BODY_INFLUENCE_M, BODY_WEIGHT],
                              obstacle_parameters(pr.obstacles[0], False)])
        qd = np.ravel(law.rate(q, base, xr, xdr, par)[0])
        damped += k["sigma"] < margin
        s = np.linalg.svd(task_jacobian(r, q, free_floating=True, rows="full"), compute_uv=False)
        if s[-2] > SOFTMIN_GAP * s[-1]:
            assert np.linalg.norm(qd - ref) <= TOL_RATE_REL * np.linalg.norm(ref)
            compared += 1
    assert damped == 6 and compared >= 8


def test_the_surrogate_brackets_minus_log_sigma_min_and_has_its_gradient():
    """soft_neg_log_sigma of J* (6 x 7, spatial7) at seeded configurations: in [-log sigma_min,
    -log sigma_min + log(6) / (2p)] (SVD), and where sigma_2 > SOFTMIN_GAP sigma_min its
    gradient is that of -log sigma_min (central differences of the SVD)."""
    r = load_problem("spatial7-reach").robot_model()
    q = ca.SX.sym("q", r.n)
    nl = soft_neg_log_sigma(get_twin(r).jstar_full(r.identity_base(), q))
    F = ca.Function("F", [q], [nl, ca.gradient(nl, q)])
    p = 2 ** SOFTMIN_SQUARINGS
    rng = np.random.default_rng(3)
    compared = 0
    for _ in range(20):
        qq = r.random_q(rng, margin=0.1)
        s = np.linalg.svd(task_jacobian(r, qq, free_floating=True, rows="full"), compute_uv=False)
        v, g = (np.ravel(np.asarray(x)) for x in F(qq))
        assert -np.log(s[-1]) - TOL_SOFTMIN <= v[0] <= -np.log(s[-1]) + np.log(6) / (2 * p) + TOL_SOFTMIN
        if s[-2] > SOFTMIN_GAP * s[-1]:
            f = lambda x: -np.log(sigma_min(r, x, free_floating=True))
            fd = np.array([(f(qq + FD_H * e) - f(qq - FD_H * e)) / (2 * FD_H) for e in np.eye(r.n)])
            assert np.linalg.norm(g - fd) <= TOL_SOFTMIN_GRAD_REL * np.linalg.norm(fd)
            compared += 1
    assert compared >= 10


def test_the_position_rows_sigma_is_the_svd():
    r = load_problem("spatial7-reach").robot_model()
    J = ca.SX.sym("J", 3, r.n)
    F = ca.Function("F", [J], [sigma_3rows(J)])
    rng = np.random.default_rng(2)
    for _ in range(20):
        qq = r.random_q(rng)
        Jq = task_jacobian(r, qq, free_floating=True, rows="position")
        assert float(F(Jq)) == pytest.approx(np.linalg.svd(Jq, compute_uv=False)[-1], rel=1e-9)


def _with_singular_values(J, s):
    """``J`` (m, n) with its singular values replaced by ``s`` (m,) (same singular vectors)."""
    U, _, Vt = np.linalg.svd(J, full_matrices=False)
    return U @ np.diag(s) @ Vt


def test_the_position_rows_sigma_where_singular_values_meet_or_vanish():
    """sigma_3rows at prescribed singular values: the smallest (or two, or all three) equal,
    the two largest equal, the smallest 1e-4 or 0 (then the floor sqrt(SIGMA_TINY)): the clipped
    acos and the floors, against max(sigma_min, sqrt(SIGMA_TINY))."""
    r = load_problem("spatial7-reach").robot_model()
    J = ca.SX.sym("J", 3, r.n)
    F = ca.Function("F", [J], [sigma_3rows(J)])
    J0 = task_jacobian(r, r.random_q(np.random.default_rng(8)), free_floating=True, rows="position")
    for s in ([1.0, 0.3, 0.3], [0.7, 0.7, 0.7], [0.9, 0.9, 0.2], [1e-3, 1e-3, 1e-3], [1.0, 0.5, 1e-4],
              [1.0, 0.5, 0.0], [1.0, 0.0, 0.0]):
        v = float(F(_with_singular_values(J0, s)))
        assert np.isfinite(v) and abs(v - max(min(s), np.sqrt(SIGMA_TINY))) <= TOL_SIGMA3_ABS, s


def test_the_surrogate_stays_finite_and_on_at_a_singularity():
    """J* of spatial7 with its smallest singular value set to 1e-8, 1e-10 or 0: the Cholesky
    pivots' floor keeps the surrogate finite (unfloored, rounding makes a pivot negative: NaN,
    whose exp(-.) < threshold test turns the -log sigma term off) and its sigma at most
    sqrt(6 SIGMA_TINY), so the term is on for any margin above that; and the rate at q = 0
    (J* rank-deficient there) is finite, with the surrogate's sigma as small."""
    p = load_problem("spatial7-reach")
    r = p.robot_model()
    Js = ca.SX.sym("J", 6, r.n)
    nl = soft_neg_log_sigma(Js)
    F = ca.Function("F", [Js], [nl, ca.gradient(nl, Js)])
    J0 = task_jacobian(r, p.start.q, free_floating=True, rows="full")
    s0 = np.linalg.svd(J0, compute_uv=False)
    for smallest in (1e-8, 1e-10, 0.0):
        v, g = (np.asarray(x) for x in F(_with_singular_values(J0, np.r_[s0[:-1], smallest])))
        assert np.all(np.isfinite(g)) and np.exp(-v.item()) <= np.sqrt(6 * SIGMA_TINY), smallest
    q = np.zeros(r.n)
    assert sigma_min(r, q) < np.sqrt(SIGMA_TINY)
    law = TrackingLaw(r, True, (), True)
    par = np.array([0.01, seed_margin(p), 1.0, p.limits.body_clearance_m + BODY_INFLUENCE_M, BODY_WEIGHT])
    base = np.asarray(p.start.base, dtype=float)
    qd, brate, sig = (np.asarray(x) for x in law.rate(q, base, r.ee_position(base, q), np.zeros(3), par))
    assert np.all(np.isfinite(qd)) and np.all(np.isfinite(brate)) and sig.item() <= np.sqrt(6 * SIGMA_TINY)


def test_the_centred_box_distance_is_the_exact_one():
    """box_sq_centred against body.closest_points (sorted pieces, numpy) and
    segment_distance.box_sq (all sign choices), segments near, across and inside a box."""
    a, b = ca.SX.sym("a", 3), ca.SX.sym("b", 3)
    half = np.array([0.3, 0.5, 0.2])
    F = ca.Function("F", [a, b], [box_sq_centred(a, b, ca.DM(half)), box_sq(a, b, ca.DM.zeros(3), ca.DM(half))])
    rng = np.random.default_rng(9)
    inside = 0
    for _ in range(500):
        A = rng.uniform(-0.8, 0.8, 3)
        B = A + rng.normal(scale=0.4, size=3)
        x, y = closest_points(A, B, half)
        ref = float(np.sum((x - y) ** 2))
        v, w = (float(z) for z in F(A, B))
        inside += ref == 0.0
        assert abs(v - ref) <= TOL_BOX_SQ_M2 and abs(w - ref) <= TOL_BOX_SQ_M2
    assert inside >= 50


def test_the_centred_box_distance_of_axis_parallel_and_degenerate_segments():
    """box_sq_centred where the face-plane crossings divide by 0 (d_i = 0 for one or two axes,
    a point), and segments in a face plane: against body.closest_points."""
    a, b = ca.SX.sym("a", 3), ca.SX.sym("b", 3)
    half = np.array([0.3, 0.5, 0.2])
    F = ca.Function("F", [a, b], [box_sq_centred(a, b, ca.DM(half))])
    rng = np.random.default_rng(10)
    for k in range(400):
        A = rng.uniform(-0.8, 0.8, 3)
        B = A + rng.normal(scale=0.4, size=3)
        axes = rng.choice(3, size=k % 4, replace=False)    # none, one, two or all three equal
        B[axes] = A[axes]
        if k % 5 == 0:                                      # in the plane of a face
            i = rng.integers(3)
            A[i] = B[i] = half[i] * rng.choice([-1.0, 1.0])
        x, y = closest_points(A, B, half)
        assert abs(float(F(A, B)) - float(np.sum((x - y) ** 2))) <= TOL_BOX_SQ_M2, (A, B)


def test_the_body_cost_and_its_gradient_are_the_reference_ones():
    """body_cost_sx and its AD gradient at seeded spatial7 configurations (many with links in the
    influence zone) against seed_tracking.body_cost, body_gradient (analytic) and central
    differences of body_cost."""
    p = load_problem("spatial7-reach")
    r = p.robot_model()
    influence = p.limits.body_clearance_m + BODY_INFLUENCE_M
    q = ca.SX.sym("q", r.n)
    c = body_cost_sx(r, q, influence)
    F = ca.Function("F", [q], [c, ca.gradient(c, q)])
    tol_cost = 2 * influence * np.sqrt(DIST_TINY) * len(body_segments(r))   # sqrt(d^2 + DIST_TINY) vs d
    rng = np.random.default_rng(4)
    near = 0
    for _ in range(30):
        qq = r.random_q(rng, margin=0.2)
        v, g = (np.ravel(np.asarray(x)) for x in F(qq))
        Q = np.vstack([qq + FD_H * e for e in np.eye(r.n)] + [qq - FD_H * e for e in np.eye(r.n)])
        cq = body_cost(r, Q, influence)
        fd = (cq[:r.n] - cq[r.n:]) / (2 * FD_H)
        assert abs(v[0] - body_cost(r, qq[None], influence)[0]) <= tol_cost
        assert np.abs(g - body_gradient(r, qq, influence)).max() <= TOL_BODY_GRAD * max(1.0, np.abs(fd).max())
        assert np.abs(g - fd).max() <= TOL_BODY_GRAD * max(1.0, np.abs(fd).max())
        near += bool(np.any(fd))
    assert near >= 10


def test_spatial_abort_at_the_same_node_as_the_reference():
    """A path far beyond the reach: sigma_min drops below half the margin on the way, and both
    laws stop at the same knot node, the nodes before it the same to the reference's differencing
    (the -log sigma term is on there)."""
    pr = load_problem("spatial7-reach")
    r = pr.robot_model()
    x0 = r.ee_position(pr.start.base, pr.start.q)
    far = Polyline(np.vstack([x0, x0 + 3.0 * (x0 - pr.start_com())]))
    m = 0.05
    assert sigma_min(r, pr.start.q) > 0.5 * m
    a, b = _compare(pr, far, m)
    print(f"\naborted at t = {a.t_end:.3f} s of {pr.horizon.duration:.3f} s (both)")
    assert a.aborted and b.aborted and 0 < a.t_end < pr.horizon.duration
    assert np.abs(a.q - b.q).max() < TOL_FD_RAD


@pytest.mark.parametrize("kind", ["box", "capsule"])
def test_a_spatial_obstacle_pushes_the_links_away(kind):
    """spatial7-reach: an obstacle on the forearm of the obstacle-free motion at mid-path; with
    its null-space term (3-D distances) the forearm passes farther from it than without."""
    free = load_problem("spatial7-reach", {"obstacles": []})
    r = free.robot_model()
    path = Polyline(np.vstack([r.ee_position(free.start.base, free.start.q), free.goal.ee_position]))
    a = track_path_compiled(free, r, path, seed_margin(free))
    k = len(a.q) // 2
    t = np.linspace(0, a.t_end, len(a.q))
    base = zero_momentum_motion(r, t, a.q, a.qd, np.asarray(free.start.base), tol=1e-8).at(t)[k]
    c = arm_segments(r, base, a.q[k])[r.n - 3].mean(axis=0)
    shape = {"box": {"half_extents": [0.03, 0.03, 0.03]},
             "capsule": {"radius": 0.02, "half_axis": [0.03, 0.0, 0.0]}}[kind]
    pr = load_problem("spatial7-reach", {"obstacles": [{"type": kind, "center": c.tolist(), **shape}]})
    b = track_path_compiled(pr, r, path, seed_margin(pr))
    without, with_term = _min_distance(pr, a, pr.obstacles[0]), _min_distance(pr, b, pr.obstacles[0])
    print(f"\n{kind}: min distance {without:.4f} m without its term, {with_term:.4f} m with")
    assert not b.aborted and with_term > without + PUSH_M
