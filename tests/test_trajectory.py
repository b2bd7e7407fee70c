"""ffplan.planner.planning.trajectory: plan arrays from an NLP solution (the CM relation of a
free-floating base is checked against pinocchio in tests/test_gauss.py)."""
from __future__ import annotations

import numpy as np

from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.planning.trajectory import final_time, trajectory
from ffplan.planner.problem.loading import load_problem


def test_final_time_fixed_and_free():
    fixed = build_ocp(load_problem("planar3-reach", {"horizon": {"duration": 2.0}}), sigma=False)
    assert final_time(fixed, {"T": [9.0]}) == fixed.duration == 2.0
    free = build_ocp(load_problem("planar3-time"), sigma=False)
    assert final_time(free, {"T": [1.25]}) == 1.25
    ranged = build_ocp(load_problem("planar3-reach"), sigma=False)      # a duration range
    assert final_time(ranged, {"T": [3.5]}) == 3.5


def test_free_flying_base_is_held_and_ee_from_pinocchio():
    pr = load_problem("planar3-edm")
    ocp = build_ocp(pr, sigma=False)
    r, N = ocp.robot, ocp.structure.N
    q = np.linspace(pr.start.q, np.asarray(pr.start.q) + 0.2, N + 1)
    t, qq, qd, base, ee = trajectory(ocp, {"q": q, "qd": np.zeros_like(q)}, 2.0)
    assert t.shape == (N + 1,) and t[-1] == 2.0 and qq is q
    assert np.allclose(base, pr.start.base)
    assert np.allclose(ee, [r.ee_position(base[k], q[k]) for k in range(N + 1)])


def test_free_floating_base_keeps_the_cm():
    pr = load_problem("planar3-reach")
    ocp = build_ocp(pr, sigma=False)
    r, N = ocp.robot, ocp.structure.N
    q = np.linspace(pr.start.q, np.asarray(pr.start.q) - 0.3, N + 1)
    att = np.linspace(0.0, 0.4, N + 1)[:, None]
    _, _, _, base, _ = trajectory(ocp, {"q": q, "qd": np.zeros_like(q), "att": att}, 2.0)
    assert np.allclose(base[:, 2], att[:, 0])
    for k in range(N + 1):
        assert np.allclose(r.com(base[k], q[k])[:2], ocp.c0[:2], atol=1e-12)
