"""ffplan.planner.planning.rate_law: the compiled seed tracking against the Python reference
(ffplan.planner.planning.seed_tracking.track_path) on seeded generated paths."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.model.base_motion import zero_momentum_motion
from ffplan.planner.model.geometry import arm_segments, segment_distance
from ffplan.planner.model.momentum import sigma_min
from ffplan.planner.planning.path_timing import Polyline
from ffplan.planner.ocp import compiled
from ffplan.planner.planning.rate_law import TrackingLaw, supported, track_path_compiled
from ffplan.planner.planning.seed_tracking import track_path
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
