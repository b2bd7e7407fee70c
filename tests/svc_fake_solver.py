"""Test scaffolding for the service tests: a solve function with scripted behaviour.

Not a test module (no ``test_`` prefix) and not a planner: the worker pool
calls :func:`fake_plan` like ``ffplan.planner.planning.session.plan`` so the pool, the server and
the client can be exercised for deadlines, crashes and load without Ipopt.
The behaviour is scripted by ``overrides["fake"]``:

* ``{"sleep_s": s}``      take ``s`` seconds, then return the canned plan;
* ``{"spin_s": s}``       burn ``s`` seconds of CPU (a stand-in for a solve, for throughput checks);
* ``{"hang": true}``      never return, ignoring ``time_budget_s`` (like an Ipopt that cannot be interrupted);
* ``{"crash": code}``     ``os._exit(code)`` mid-solve;
* ``{"raise": CODE}``     raise the typed error with that code;
* ``{"boom": true}``      raise a plain ``ZeroDivisionError`` (must become INTERNAL);
* ``{"raise_first": CODE}`` raise the typed error on the first call of the process only;
* ``{"alloc_mb": m}``     allocate (and touch) ``m`` MiB before answering (a runaway solve);
* ``{"fail": CODE}``      return the canned plan failed with that error code (not raised).

:func:`honest_plan`, :func:`answering_plan` and :func:`forged_plan` are solve functions for the
trust tests: a planar2 swing whose base motion and end-effector path follow from its joint
trajectory (it passes the replay, but answers no shipped request), the real planner's plan of
the request, and that plan with its last joint knot changed but its claims kept (a forgery the
replay catches).

:func:`echo` is a *call* task function (``{"call": "svc_fake_solver:echo", "args": ...}``).

The canned plan records what the worker received (problem, time budget, seed,
pid) in ``extra`` so tests can check what crossed the process boundary.
"""
from __future__ import annotations

import os
import time

import numpy as np

from ffplan.planner import errors
from ffplan.planner.model import simulate
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay, verification_dict
from ffplan.planner.results.sampling import plan_robot

FORGED_JOINT_SHIFT_RAD = 0.2     # the forger's change of the last joint knot [rad]

_CODES = {"INFEASIBLE": errors.InfeasibleError, "INVALID_PROBLEM": errors.ProblemError,
          "UNREACHABLE_GOAL": errors.UnreachableGoalError, "SOLVER_FAILED": errors.SolverFailedError,
          "TIMEOUT": errors.PlanTimeoutError}
_calls = {"n": 0}


def echo(args):
    """A call-task function: what it got, and where it ran."""
    if isinstance(args, dict) and args.get("boom"):
        return 1 / 0
    return {"args": args, "pid": os.getpid()}


def fake_plan(problem, overrides=None, *, time_budget_s=None, warm_start=True, seed=None):
    """Scripted stand-in for ``ffplan.planner.planning.session.plan`` (see the module docstring)."""
    fake = dict((overrides or {}).get("fake", {}))
    _calls["n"] += 1
    if "raise_first" in fake and _calls["n"] == 1:
        raise _CODES[fake["raise_first"]]("scripted first-call failure", field="fake.raise_first")
    if fake.get("hang"):
        while True:                       # stuck solver: only SIGKILL ends this
            time.sleep(0.05)
    if "crash" in fake:
        os._exit(int(fake["crash"]))
    if "raise" in fake:
        raise _CODES[fake["raise"]]("scripted failure", field="fake.raise", value=fake["raise"])
    if fake.get("boom"):
        return 1 / 0
    hog = np.ones(int(fake.get("alloc_mb", 0)) * 2**17)     # 2**17 float64 = 1 MiB
    spin_end = time.process_time() + float(fake.get("spin_s", 0.0))
    x = 0
    while time.process_time() < spin_end:
        x += sum(range(1000))
    end = time.monotonic() + float(fake.get("sleep_s", 0.0))
    while time.monotonic() < end:         # simulated work (inside the worker process)
        time.sleep(min(0.01, max(0.0, end - time.monotonic())))
    t = np.linspace(0.0, 1.0, 3)
    q = np.zeros((3, 2))
    name = problem if isinstance(problem, str) else str(problem.get("name", "inline"))
    failed = fake.get("fail")
    return Plan(problem=name, status="failed" if failed else "solved",
                error={"code": failed, "message": "scripted failed plan"} if failed else None,
                robot={"urdf": "problems/robots/planar2.urdf", "root": "planar", "ee_frame": "ee"},
                mode="free-floating", goal={"ee_position": [1.0, 0.0]}, joint_names=["j1", "j2"],
                t=t, q=q, qd=q.copy(), base=np.zeros((3, 3)), ee=np.zeros((3, 2)),
                metrics={"solve_time_s": 0.0}, verification={"passed": True},
                extra={"fake": True, "pid": os.getpid(), "time_budget_s": time_budget_s, "seed": seed,
                       "warm_start": warm_start, "overrides": overrides, "calls": _calls["n"],
                       "omp_threads": os.environ.get("OMP_NUM_THREADS"), "alloc_mb": hog.nbytes // 2**20})


def honest_plan(problem, overrides=None, *, time_budget_s=None, warm_start=True, seed=None):
    """A planar2 swing whose base and end-effector claims are integrated from its joints."""
    name = problem if isinstance(problem, str) else str(problem.get("name", "inline"))
    t = np.linspace(0.0, 2.0, 9)
    s = 3 * (t / t[-1]) ** 2 - 2 * (t / t[-1]) ** 3          # smooth 0 -> 1, zero end rates
    sd = (6 * t / t[-1] ** 2) * (1 - t / t[-1])
    q = np.outer(s, [0.6, -0.4])
    qd = np.outer(sd, [0.6, -0.4])
    plan = Plan(problem=name, status="solved",
                robot={"urdf": "problems/robots/planar2.urdf", "root": "planar", "ee_frame": "ee"},
                mode="free-floating", goal={"ee_position": [1.0, 0.0]}, joint_names=["j1", "j2"],
                t=t, q=q, qd=qd, base=np.zeros((len(t), 3)), ee=np.zeros((len(t), 2)),
                metrics={"solve_time_s": 0.0}, verification={"passed": True},
                extra={"fake": "honest", "pid": os.getpid()})
    sim = simulate.free_floating(plan_robot(plan), t, q, qd, np.zeros(3))
    plan.base, plan.ee = sim.base, sim.ee
    plan.verification = verification_dict(replay(plan))
    return plan


def answering_plan(problem, overrides=None, *, time_budget_s=None, warm_start=True, seed=None):
    """The real planner's plan of the request (an honest node that answers what was asked)."""
    from ffplan.planner.planning.session import plan as real_plan
    kw = {} if time_budget_s is None else {"time_budget_s": time_budget_s}
    return real_plan(problem, overrides, warm_start=warm_start, seed=seed, **kw)


def forged_plan(problem, overrides=None, *, time_budget_s=None, warm_start=True, seed=None):
    """:func:`answering_plan` with the last joint knot moved and the claims left as they were."""
    plan = answering_plan(problem, overrides, time_budget_s=time_budget_s)
    q = np.array(plan.q, dtype=float)
    q[-1, 0] += FORGED_JOINT_SHIFT_RAD
    plan.q = q
    plan.extra["fake"] = "forged"
    return plan
