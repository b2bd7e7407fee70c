"""Closing the loop: a controller on the plant's torque-level dynamics, saturated and recorded.

:func:`closed_loop` integrates ``M(qfull) dv + h(qfull, v) = [w_base; tau]`` of the plant with
:func:`ffplan.planner.model.simulate.torque_driven` (``pin.aba``, classical RK4 in tangent
coordinates of the configuration manifold) at a fixed step; the controller is sampled at
the start of every step and its output, clipped to the actuator limits, held over the step
(zero-order hold, as a digital controller).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ffplan.planner.model import simulate as sim
from ffplan.planner.model.robot import Robot

log = logging.getLogger(__name__)

__all__ = ["DT", "DIVERGE_SPEED", "LoopTrace", "closed_loop"]

DT = 1e-3                    # default integration / control step [s]
DIVERGE_SPEED = 1e3          # |v|_inf above this [rad/s, m/s] stops the run as diverged


@dataclass
class LoopTrace:
    """Raw closed-loop trajectory of :func:`closed_loop` (grid ``t_i = i dt``, K samples)."""

    t: np.ndarray          # (K,) [s]
    qfull: np.ndarray      # (K, nq)
    v: np.ndarray          # (K, nv)
    tau: np.ndarray        # (K, n) applied (saturated) joint torques [N m], held over [t_i, t_i+dt)
    wrench: np.ndarray     # (K, nb) applied base wrench, base frame [N, N m]
    tau_cmd: np.ndarray    # (K, n) commanded (before saturation)
    wrench_cmd: np.ndarray  # (K, nb)
    task_error: np.ndarray | None   # (K, m) controller's error, when it reports one (coordinated)
    diverged: bool
    steps: int


class _Diverged(Exception):
    """Internal: stops the integration (non-finite state or command, runaway speed)."""


class _SampledController:
    """The controller sampled at each step: checks, saturates and records its commands."""

    def __init__(self, robot: Robot, controller, tau_limit, wrench_limit):
        self.robot, self.controller = robot, controller
        self.tau_limit, self.wrench_limit = tau_limit, wrench_limit
        self.flying = getattr(controller, "free_flying", False)
        self.has_err = hasattr(controller, "last_error")
        self.rec = {"q": [], "v": [], "tau": [], "w": [], "tau_c": [], "w_c": [], "e": []}
        self.pending_wrench = None

    def _command(self, t, qf, v):
        if not (np.all(np.isfinite(qf)) and np.all(np.isfinite(v))) or np.max(np.abs(v)) > DIVERGE_SPEED:
            log.warning("simulation diverged at t = %.4g s", t)
            raise _Diverged
        try:
            out = self.controller(t, qf, v)
        except np.linalg.LinAlgError as exc:       # an inverse-Jacobian law at a singularity
            log.warning("controller failed at t = %.4g s: %s", t, exc)
            raise _Diverged from exc
        if self.flying:
            tau_c, w_c = (np.asarray(x, dtype=float) for x in out)
        else:
            tau_c, w_c = np.asarray(out, dtype=float), np.zeros(self.robot.nb)
        if not (np.all(np.isfinite(tau_c)) and np.all(np.isfinite(w_c))):
            log.warning("controller output not finite at t = %.4g s", t)
            raise _Diverged
        return tau_c, w_c

    def __call__(self, t, qf, v):
        """Saturated ``(tau, w)`` at the state ``(qf, v)``, recorded with the commands."""
        tau_c, w_c = self._command(t, qf, v)
        tau = tau_c if self.tau_limit is None else np.clip(tau_c, -self.tau_limit, self.tau_limit)
        w = w_c if self.wrench_limit is None else np.clip(w_c, -self.wrench_limit, self.wrench_limit)
        for k, x in (("q", qf), ("v", v), ("tau", tau), ("w", w), ("tau_c", tau_c), ("w_c", w_c)):
            self.rec[k].append(np.array(x, dtype=float))
        if self.has_err:
            self.rec["e"].append(np.array(self.controller.last_error, dtype=float))
        return tau, w

    def tau_fn(self, t, qf, v):
        tau, self.pending_wrench = self(t, qf, v)
        return tau

    def wrench_fn(self, t, qf, v):
        return self.pending_wrench

    def trace(self, qfull0, v0, dt: float, diverged: bool) -> LoopTrace:
        rec, n, nb = self.rec, self.robot.n, self.robot.nb
        K = len(rec["q"])
        if K == 0:                                     # diverged before the first command
            rec["q"], rec["v"] = [np.asarray(qfull0, dtype=float)], [np.asarray(v0, dtype=float)]
            for k, m in (("tau", n), ("w", nb), ("tau_c", n), ("w_c", nb)):
                rec[k] = [np.zeros(m)]
            K = 1
        E = np.array(rec["e"][:K]) if self.has_err and rec["e"] else None
        return LoopTrace(t=np.arange(K) * dt, qfull=np.array(rec["q"]), v=np.array(rec["v"]),
                         tau=np.array(rec["tau"]), wrench=np.array(rec["w"]), tau_cmd=np.array(rec["tau_c"]),
                         wrench_cmd=np.array(rec["w_c"]), task_error=E, diverged=diverged, steps=K - 1)


def closed_loop(robot: Robot, controller, qfull0, v0, T: float, dt: float = DT,
                tau_limit=None, wrench_limit=None) -> LoopTrace:
    """Integrate the plant ``robot`` under ``controller`` (module docstring).

    The integrator is :func:`ffplan.planner.model.simulate.torque_driven`; this wraps the
    controller, saturates its output and records what was commanded and applied.

    Args:
        robot: the plant (true model).
        controller: free-floating ``ctrl(t, qfull, v) -> tau`` or free-flying
            (``controller.free_flying``) ``-> (tau, wrench)``.
        qfull0, v0: initial state, shapes (nq,), (nv,).
        T: duration [s]; dt: step [s].
        tau_limit: joint torque limits [N m], shape (n,) (None: no saturation).
        wrench_limit: per-axis base wrench limits, shape (nb,) (None: no saturation).

    Stops early (``diverged = True``) when the state or the command becomes
    non-finite, ``|v|_inf > DIVERGE_SPEED`` or the controller raises
    ``LinAlgError``; the trace then ends at the last good state.
    """
    ctrl = _SampledController(robot, controller, tau_limit, wrench_limit)
    diverged = False
    try:
        res = sim.torque_driven(robot, qfull0, v0, ctrl.tau_fn, T, dt, base_wrench_fn=ctrl.wrench_fn,
                                model=robot.model)
        try:                                       # the command at the final state (for the record)
            ctrl(res.t[-1], res.qfull[-1], res.v[-1])
        except _Diverged:
            diverged = True
    except _Diverged:
        diverged = True
    return ctrl.trace(qfull0, v0, dt, diverged)
