"""Resolved-rate motion (ffplan.planner.model.resolved_rate): the rate law and its integration.

Ground truth: closed forms for the schemes (a linear ODE), pinocchio's CM for the base that
follows momentum, and the pseudo-inverse identities.
"""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.resolved_rate import (
    damped_pinv,
    integrate_rates,
    smoothstep,
    track_path,
    tracking_rate,
)
from ffplan.planner.model.robot import get_robot

TOL_EXACT = 1e-12         # identities of the pseudo-inverse / same arithmetic
TOL_CM_M = {"rk4": 1e-9, "midpoint": 1e-6}   # CM drift of a free-floating integration [m]


def test_damped_pinv_and_the_rate_law():
    rng = np.random.default_rng(1)
    J = rng.normal(size=(2, 4))
    assert np.allclose(damped_pinv(J), np.linalg.pinv(J), atol=TOL_EXACT)
    lam = 0.3
    D = damped_pinv(J, lam)
    assert np.allclose(D, J.T @ np.linalg.inv(J @ J.T + lam ** 2 * np.eye(2)), atol=TOL_EXACT)
    xd, e, z = rng.normal(size=2), rng.normal(size=2), rng.normal(size=4)
    qd = tracking_rate(J, xd, e, 5.0, null_rate=z)
    assert np.allclose(J @ qd, xd + 5.0 * e, atol=1e-10)          # the null term does not move x
    assert np.allclose(qd - tracking_rate(J, xd, e, 5.0), (np.eye(4) - np.linalg.pinv(J) @ J) @ z)


def test_schemes_on_a_linear_ode():
    """qd = -q: RK4 error O(h^4), midpoint O(h^2); rates recorded at the nodes; abort stops."""
    robot = get_robot("planar3")
    q0 = np.array([1.0, -2.0, 0.5])

    def rate(t, q, b):
        return -q

    exact = q0 * np.exp(-1.0)
    errs = {}
    for scheme in ("rk4", "midpoint"):
        for steps in (10, 20):
            tr = integrate_rates(robot, rate, q0, 1.0, steps, scheme=scheme)
            errs[scheme, steps] = np.abs(tr.q[-1] - exact).max()
            assert tr.base is None and not tr.aborted and tr.t[-1] == 1.0
            assert np.allclose(tr.qd, -tr.q)
    assert errs["rk4", 10] / errs["rk4", 20] > 14 and errs["midpoint", 10] / errs["midpoint", 20] > 3.5
    tr = integrate_rates(robot, rate, q0, 1.0, 10, end_rate=False, abort=lambda k, q, b: k == 4)
    assert tr.aborted and len(tr.q) == 5 and not tr.qd[-1].any()
    with pytest.raises(InvalidRequestError):
        integrate_rates(robot, rate, q0, 1.0, 10, scheme="euler")


@pytest.mark.parametrize("name", ("planar3", "spatial7"))
def test_base_follows_momentum_or_is_held(name):
    robot = get_robot(name)
    rng = np.random.default_rng(2)
    q0, base0 = robot.random_q(rng, 0.5), robot.random_base(rng)
    w = rng.normal(size=robot.n)

    def rate(t, q, b):
        return 0.3 * np.sin(2 * t) * w

    for scheme in ("rk4", "midpoint"):
        tr = integrate_rates(robot, rate, q0, 1.0, 100, base0=base0, scheme=scheme)
        c = np.array([robot.com(b, q) for b, q in zip(tr.base, tr.q)])
        assert np.abs(c - c[0]).max() < TOL_CM_M[scheme], scheme
        if not robot.planar:
            assert np.allclose(np.linalg.norm(tr.base[:, 3:7], axis=1), 1.0, atol=TOL_EXACT)
    held = integrate_rates(robot, rate, q0, 1.0, 20, base0=base0, free_floating=False)
    assert np.allclose(held.base, np.tile(base0, (21, 1)), atol=TOL_EXACT, rtol=0)


def test_track_path_follows_a_short_segment():
    """Free-floating tracking of a straight segment from the start: ends on the goal, the CM stays."""
    robot = get_robot("planar3")
    base0, q0 = robot.identity_base(), np.array([0.6, 1.2, 0.9])
    x0 = robot.ee_position(base0, q0)
    x1 = x0 + np.array([0.1, -0.05])

    def path(s):
        return x0 + s * (x1 - x0), x1 - x0

    res = track_path(robot, base0, q0, path, T=2.0, steps=100)
    assert res.final_error < 1e-5 and res.max_tracking_error < 1e-3
    assert res.min_sigma == pytest.approx(min(mo.sigma_min(robot, q) for q in res.q), rel=1e-9)
    c = np.array([robot.com(b, q) for b, q in zip(res.base, res.q)])
    assert np.abs(c - c[0]).max() < TOL_CM_M["rk4"]
    assert smoothstep(0.0, 2.0) == (0.0, 0.0) and smoothstep(2.0, 2.0) == (1.0, 0.0)
    assert smoothstep(1.0, 2.0)[0] == 0.5
