"""ffplan.planner.planning.warmstart: the solution library (nearest lookup, eviction, keys) and its
use by a planning session."""
from __future__ import annotations

import threading

import numpy as np

from ffplan.planner.planning.session import Planner
from ffplan.planner.planning.warmstart import SolutionLibrary, features, max_distance
from ffplan.planner.problem.loading import load_problem


def _entry(lib, key, f, tag):
    lib.add(key, f, x=np.full(3, tag), lam_x=np.zeros(3), lam_g=np.full(2, tag), meta={"tag": tag})


def test_nearest_entry_of_the_same_key():
    lib = SolutionLibrary()
    assert lib.nearest("a", [0.0, 0.0]) is None
    _entry(lib, "a", [0.0, 0.0], 1.0)
    _entry(lib, "a", [1.0, 1.0], 2.0)
    _entry(lib, "b", [0.9, 0.9], 3.0)
    e, d = lib.nearest("a", [0.8, 0.7])
    assert e.meta["tag"] == 2.0 and np.isclose(d, np.hypot(0.2, 0.3))
    e, _ = lib.nearest("b", [0.0, 0.0])
    assert e.meta["tag"] == 3.0
    assert lib.size() == 3 and lib.size("a") == 2
    # features of another length (another robot under a colliding key) are ignored
    assert lib.nearest("a", [0.0, 0.0, 0.0]) is None


def test_eviction_and_replacement():
    lib = SolutionLibrary(max_per_key=3)
    for i in range(5):
        _entry(lib, "k", [float(i)], float(i))
    assert lib.size("k") == 3
    e, _ = lib.nearest("k", [0.0])          # 0 and 1 were evicted, oldest first
    assert e.meta["tag"] == 2.0
    _entry(lib, "k", [2.0], 20.0)            # same features: replaced, not duplicated
    assert lib.size("k") == 3
    assert lib.nearest("k", [2.0])[0].meta["tag"] == 20.0
    lib.clear()
    assert lib.size() == 0


def test_copies_are_stored():
    lib = SolutionLibrary()
    x = np.zeros(3)
    lib.add("k", [0.0], x, np.zeros(3), None)
    x[:] = 7
    assert np.all(lib.nearest("k", [0.0])[0].x == 0)


def test_thread_safe_adds():
    lib = SolutionLibrary(max_per_key=10_000)

    def work(j):
        for i in range(200):
            _entry(lib, "k", [float(j), float(i)], float(i))

    th = [threading.Thread(target=work, args=(j,)) for j in range(4)]
    for t in th:
        t.start()
    for t in th:
        t.join()
    assert lib.size("k") == 800


def test_features_distinguish_requests():
    a = load_problem("planar3-reach")
    b = load_problem("planar3-reach", {"goal": {"ee_position": [0.40, 0.30]}})
    fa, fb = features(a), features(b)
    assert fa.shape == fb.shape
    assert not np.allclose(fa, fb)
    assert np.allclose(fa, features(load_problem("planar3-reach")))


def test_an_obstacle_moved_on_the_sweep_makes_a_library_plan_too_far():
    from ffplan.planner.planning.warmstart import max_distance
    shipped = load_problem("planar3-obstacle")
    moved = load_problem("planar3-obstacle", {"obstacles": [{"type": "sphere", "center": [-0.07, 0.65],
                                                             "radius": 0.09}]})
    nudged = load_problem("planar3-obstacle", {"obstacles": [{"type": "sphere", "center": [0.088, 0.344],
                                                              "radius": 0.06}]})
    d = lambda p, q: float(np.linalg.norm(features(p) - features(q)))   # noqa: E731
    assert d(shipped, moved) > max_distance(True)           # elsewhere on the sweep: not a warm start
    assert 0 < d(shipped, nudged) < max_distance(True)      # 1 cm away: still one


BUDGET_S = 120.0   # generous: the OMPL seed alone can take ~10 s on a loaded 2-core machine
PLANNER = Planner()   # one session for the planning tests below (each empties its library first)


def test_plan_uses_the_library_and_saves_iterations():
    planner = PLANNER
    lib = planner.library
    lib.clear()
    cold = planner.plan("planar3-reach", {"goal": {"ee_position": [0.42, 0.33]}}, warm_start=False,
                        time_budget_s=BUDGET_S)
    assert cold.solved and cold.metrics["guess"] == "seed"
    warm = planner.plan("planar3-reach", {"goal": {"ee_position": [0.44, 0.31]}}, time_budget_s=BUDGET_S)
    assert warm.solved, warm.error
    assert warm.metrics["guess"] == "warm" and warm.metrics["warm_started"]
    print(f"cold (seed) {cold.metrics['ipopt_iterations']} iterations "
          f"{cold.metrics['solve_time_s'] * 1e3:.1f} ms; warm {warm.metrics['ipopt_iterations']} "
          f"iterations {warm.metrics['solve_time_s'] * 1e3:.1f} ms")
    assert warm.metrics["ipopt_iterations"] <= cold.metrics["ipopt_iterations"]
    # a solved plan is added to the library; warm_start=False neither reads nor is hurt by it
    n = lib.size()
    assert n >= 2
    again = planner.plan("planar3-reach", {"goal": {"ee_position": [0.44, 0.31]}}, warm_start=False,
                         time_budget_s=BUDGET_S)
    assert again.metrics["guess"] == "seed" and again.solved


def test_far_neighbour_is_not_used():
    planner = PLANNER
    planner.library.clear()
    a = planner.plan("planar3-reach", {"goal": {"ee_position": [0.42, 0.33]}}, time_budget_s=BUDGET_S)
    assert a.solved
    far = [-0.30, -0.35]
    pr = load_problem("planar3-reach", {"goal": {"ee_position": far}})
    d = float(np.linalg.norm(features(pr) - features(load_problem(
        "planar3-reach", {"goal": {"ee_position": [0.42, 0.33]}}))))
    assert d > max_distance(True)
    b = planner.plan("planar3-reach", {"goal": {"ee_position": far}}, time_budget_s=BUDGET_S)
    assert b.metrics["guess"] == "seed"
    assert abs(b.extra["library_nearest_distance"] - d) < 1e-9
