"""The closed loop (ffplan.planner.sim.closed_loop): the plant under a controller, saturated."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.model import simulate as sim
from ffplan.planner.model.robot import get_robot
from ffplan.planner.sim import closed_loop as ex

TOL_SAME = 1e-12          # two integrations of the same ODE with the same scheme [rad, rad/s]
SEED = 11


class _PD:
    """A plain joint PD law used to compare integrators (no model inside)."""

    free_flying = False

    def __init__(self, robot, q_goal):
        self.robot, self.q_goal = robot, np.asarray(q_goal)

    def __call__(self, t, qf, v):
        return 8.0 * (self.q_goal - qf[self.robot.nbq:]) - 3.0 * v[self.robot.nb:] + np.sin(3 * t)


@pytest.mark.parametrize("name", ("planar3", "spatial7"))
def test_closed_loop_matches_simulate_torque_driven(name):
    """closed_loop and ffplan.planner.model.simulate.torque_driven integrate the same ODE with the same RK4 / ZOH."""
    robot = get_robot(name)
    rng = np.random.default_rng(SEED)
    q0 = robot.random_q(rng)
    qf0 = robot.qfull(robot.random_base(rng), q0)
    qd0 = rng.uniform(-0.2, 0.2, robot.n)
    v0 = np.concatenate([mo.base_rate_map(robot, q0) @ qd0, qd0])
    law = _PD(robot, robot.random_q(rng))
    a = ex.closed_loop(robot, law, qf0, v0, T=0.3, dt=2e-3)
    b = sim.torque_driven(robot, qf0, v0, law, T=0.3, dt=2e-3)
    dq = max(np.max(np.abs(pin.difference(robot.model, x, y))) for x, y in zip(a.qfull, b.qfull))
    assert a.qfull.shape == b.qfull.shape and not a.diverged
    assert dq < TOL_SAME and np.max(np.abs(a.v - b.v)) < TOL_SAME


def test_closed_loop_conserves_momentum_free_floating():
    """Base unactuated: the system momentum stays at its (zero) start value under any joint torques."""
    robot = get_robot("planar3")
    rng = np.random.default_rng(SEED + 1)
    q0 = robot.random_q(rng)
    qf0 = robot.qfull(robot.identity_base(), q0)
    law = _PD(robot, robot.random_q(rng))
    tr = ex.closed_loop(robot, law, qf0, np.zeros(robot.model.nv), T=1.0, dt=1e-3)
    h = [mo.momentum(robot, *robot.split(x), v) for x, v in zip(tr.qfull[::50], tr.v[::50])]
    assert np.max(np.abs(h)) < 1e-9


def test_saturation_clips_applied_torque():
    robot = get_robot("planar3")
    law = _PD(robot, [2.0, -2.0, 2.0])
    lim = np.array([1.0, 0.5, 0.25])
    tr = ex.closed_loop(robot, law, robot.qfull(robot.identity_base(), np.zeros(3)), np.zeros(6), T=0.2,
                        dt=1e-3, tau_limit=lim)
    assert np.all(np.abs(tr.tau) <= lim + 1e-15)
    assert np.any(np.abs(tr.tau_cmd) > lim)            # the law asked for more


class _Runaway:
    """A law that blows up after a few steps (and one that raises), to test the divergence stop."""

    free_flying = False

    def __init__(self, robot, raise_at=None):
        self.robot, self.raise_at, self.calls = robot, raise_at, 0

    def __call__(self, t, qf, v):
        self.calls += 1
        if self.raise_at is not None and self.calls > self.raise_at:
            raise np.linalg.LinAlgError("singular")
        return np.full(self.robot.n, 1e9 if self.raise_at is None and self.calls > 3 else 0.0)


def test_divergence_stops_the_run():
    robot = get_robot("planar3")
    qf0 = robot.qfull(robot.identity_base(), np.zeros(3))
    tr = ex.closed_loop(robot, _Runaway(robot), qf0, np.zeros(6), T=1.0, dt=1e-3)
    assert tr.diverged and tr.steps < 100 and np.all(np.isfinite(tr.qfull))
    tr = ex.closed_loop(robot, _Runaway(robot, raise_at=5), qf0, np.zeros(6), T=1.0, dt=1e-3)
    assert tr.diverged and tr.steps == 4
