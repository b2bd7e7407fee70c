"""The worker process of :class:`ffplan.planner.pool.pool.WorkerPool`, and the solve call it makes.

Ipopt cannot be interrupted and holds its thread, so every solve runs in a worker process that
the pool can kill.  A worker imports its solve function (``"module:function"``) once, reports
ready, then answers one task at a time from its pipe until it receives ``None`` or the pipe
closes.  Messages, worker to pool::

    ("ready", pid)
    ("fatal", message)                                       the solve function cannot be loaded
    ("result", task id, ok, plan JSON bytes | error dict, plan status | None, seconds, info)
    ("value", task id, value, seconds)                       answer of a "call" task

A plan task is a dict ``{"problem", "overrides"?, "time_budget_s"?, "warm_start"?, "seed"?}``
and calls ``fn(problem, overrides, time_budget_s=..., warm_start=..., seed=...)``, which returns
a :class:`ffplan.planner.results.plan.Plan` (or a plan dict).  A *call* task
``{"call": "module:function", "args": ...}`` runs ``function(args)`` in the worker and sends the
(picklable) return value back: batch uses it to replay plans on disk in the workers.

Typed errors (:class:`~ffplan.planner.errors.FFPlanError`) become error dicts with their code;
any other exception becomes ``INTERNAL`` (with the traceback under ``"traceback"``), so one bad
task never ends the worker.  A worker's address space is capped (``RLIMIT_AS``,
:func:`set_memory_limit`); a solve that hits the cap (``MemoryError``) is answered
``RESOURCE_LIMIT`` and the worker then exits, so the pool replaces it with a fresh process.  Workers ignore SIGINT (the parent handles Ctrl-C) and die with their
parent (``PR_SET_PDEATHSIG`` on Linux, plus a check of the parent pid between tasks).
"""
from __future__ import annotations

import contextlib
import ctypes
import importlib
import json
import logging
import os
import resource
import signal
import sys
import threading
import time
import traceback
from typing import Callable, Iterator

from ffplan.planner.errors import FFPlanError, InvalidRequestError, ResourceLimitError

log = logging.getLogger(__name__)

DEFAULT_TARGET = "ffplan.planner.planning.session:plan"
MEMORY_LIMIT_ENV = "FFPLAN_WORKER_MEMORY_MB"   # the default cap [MiB] of every pool's workers (0: none)
DEFAULT_MEMORY_LIMIT_MB = 4096   # [MiB] cap of a worker's address space (at most RAM_FRACTION / workers)
MIN_MEMORY_LIMIT_MB = 512        # [MiB] smallest cap accepted: a planner worker maps 0.5-0.9 GiB
DEFAULT_MEMORY_FLOOR_MB = 1536   # [MiB] the default cap never goes below this (a spatial solve's headroom)
RAM_FRACTION = 0.75              # the workers' caps together stay below this share of the RAM
_MEMORY = {"limit_mb": None}     # this process's cap (set by set_memory_limit)
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
PR_SET_PDEATHSIG = 1

_env_lock = threading.Lock()


def set_pdeathsig() -> None:
    """Ask Linux to SIGKILL this process when its parent dies (no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):
        log.debug("prctl(PR_SET_PDEATHSIG) not available")


@contextlib.contextmanager
def single_threaded_env() -> Iterator[None]:
    """While active, the BLAS / OpenMP thread variables of :data:`THREAD_ENV` default to 1.

    A process started inside inherits them (one BLAS thread per worker, so ``n`` workers use
    ``n`` cores); variables the user set are left alone, and the environment is restored after.
    """
    with _env_lock:
        saved = {k: os.environ.get(k) for k in THREAD_ENV}
        for k in THREAD_ENV:
            os.environ.setdefault(k, "1")
        try:
            yield
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


def check_memory_limit(mb, field: str) -> int:
    """A memory cap [MiB]: 0 (no cap) or an integer >= :data:`MIN_MEMORY_LIMIT_MB`."""
    if isinstance(mb, bool) or not isinstance(mb, int) or not (mb == 0 or mb >= MIN_MEMORY_LIMIT_MB):
        raise InvalidRequestError("worker memory cap must be 0 (none) or an integer number of MiB",
                                  field=field, value=mb, allowed=f"0 or >= {MIN_MEMORY_LIMIT_MB} MiB")
    return mb


def default_memory_limit_mb(n_workers: int) -> int:
    """The default cap [MiB] of each of ``n_workers`` workers: ``$FFPLAN_WORKER_MEMORY_MB`` if
    set, else :data:`DEFAULT_MEMORY_LIMIT_MB` or :data:`RAM_FRACTION` of the RAM shared by the
    workers if that is less (never below :data:`DEFAULT_MEMORY_FLOOR_MB`)."""
    env = os.environ.get(MEMORY_LIMIT_ENV, "").strip()
    if env:
        try:
            return check_memory_limit(int(env), MEMORY_LIMIT_ENV)
        except ValueError:
            raise InvalidRequestError("not an integer number of MiB", field=MEMORY_LIMIT_ENV, value=env,
                                      allowed=f"0 or >= {MIN_MEMORY_LIMIT_MB}") from None
    try:
        ram_mb = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20
    except (ValueError, OSError, AttributeError):
        return DEFAULT_MEMORY_LIMIT_MB
    share = int(RAM_FRACTION * ram_mb / max(1, n_workers))
    return max(DEFAULT_MEMORY_FLOOR_MB, min(DEFAULT_MEMORY_LIMIT_MB, share))


def set_memory_limit(limit_mb: int | None) -> None:
    """Cap this process's address space (``RLIMIT_AS``) at ``limit_mb`` [MiB] (None / 0: leave
    it; never above the hard limit).  Allocations beyond it raise ``MemoryError``."""
    if not limit_mb:
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    want = int(limit_mb) * 2**20
    if hard != resource.RLIM_INFINITY:
        want = min(want, hard)
    try:
        resource.setrlimit(resource.RLIMIT_AS, (want, hard))
        _MEMORY["limit_mb"] = want // 2**20
    except (ValueError, OSError) as exc:
        log.warning("cannot cap the worker's memory at %s MiB: %s", limit_mb, exc)


def out_of_memory(exc: BaseException) -> bool:
    """Whether ``exc`` says an allocation failed: ``MemoryError``, or CasADi's C++
    ``std::bad_alloc`` re-raised as ``RuntimeError``."""
    return isinstance(exc, MemoryError) or (isinstance(exc, RuntimeError) and "bad_alloc" in str(exc))


def resource_error() -> dict:
    """The ``RESOURCE_LIMIT`` error dict of a solve that ran out of the worker's memory cap."""
    cap = _MEMORY["limit_mb"]
    return ResourceLimitError(f"the solve ran out of the worker's memory cap ({cap} MiB)" if cap
                              else "the solve ran out of memory", field="problem",
                              allowed=f"requests that fit in {cap} MiB" if cap else None,
                              hint="fewer intervals or obstacles; the worker was replaced").to_dict()


def resolve_target(target: str, field: str = "target") -> Callable:
    """``"package.module:function"`` -> the function (imports the module).

    Raises:
        InvalidRequestError: not ``module:function``, the module does not import, or it has no
            such function (``field`` names the option that gave ``target``).
    """
    mod, sep, name = str(target).partition(":")
    if not isinstance(target, str) or not sep or not mod or not name:
        raise InvalidRequestError(f"{field} must be 'module:function'", field=field, value=target,
                                  allowed="e.g. ffplan.planner.planning.session:plan")
    try:
        m = importlib.import_module(mod)
    except ImportError as exc:
        raise InvalidRequestError(f"cannot import {field} module {mod}: {exc}", field=field,
                                  value=target) from exc
    fn = getattr(m, name, None)
    if not callable(fn):
        raise InvalidRequestError(f"{mod} has no function {name}", field=field, value=target)
    return fn


def plan_dict(plan) -> dict:
    """The plan JSON dict of what a solve function returned (a Plan or a dict)."""
    if isinstance(plan, dict):
        return plan
    if hasattr(plan, "to_dict"):
        return plan.to_dict()
    raise TypeError(f"solve function returned {type(plan).__name__}, not a Plan")


def internal_error(exc: BaseException) -> dict:
    """The ``INTERNAL`` error dict of an unexpected exception (with its traceback)."""
    return {"code": "INTERNAL", "message": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=20)}


def solve(fn: Callable, req: dict) -> tuple[dict | None, dict | None]:
    """Run one plan request through ``fn``: ``(plan dict, None)`` or ``(None, error dict)``.

    Every exception is caught on purpose: one bad request must not end the worker (or a batch).
    """
    try:
        plan = fn(req["problem"], req.get("overrides"), time_budget_s=req.get("time_budget_s"),
                  warm_start=req.get("warm_start", True), seed=req.get("seed"))
        return plan_dict(plan), None
    except FFPlanError as exc:
        return None, exc.to_dict()
    except Exception as exc:   # noqa: BLE001 - the worker must survive and report anything the solver raises
        if out_of_memory(exc):
            log.error("solve ran out of memory (cap %s MiB): %s", _MEMORY["limit_mb"], str(exc)[:200])
            return None, resource_error()
        log.error("solve raised %s\n%s", type(exc).__name__, traceback.format_exc())
        return None, internal_error(exc)


def outcome_code(plan: dict | None, error: dict | None) -> str | None:
    """The error code of a :func:`solve` outcome (None for a solved plan)."""
    if plan is not None:
        return None if plan.get("status") == "solved" else (plan.get("error") or {}).get("code")
    return (error or {}).get("code")


def _plan_task(fn: Callable, req: dict, retry: bool) -> tuple:
    """One plan task: the ``"result"`` message fields after the task id.

    With ``retry`` (the worker's first plan, and the pool asked for it) a ``TIMEOUT`` is tried
    once more: the first plan of a process fills its caches (NLP build, workspace analysis), so
    a budget that ran out on that alone says nothing of the request.
    """
    info: dict = {}
    t0 = time.monotonic()
    plan, err = solve(fn, req)
    if retry and outcome_code(plan, err) == "TIMEOUT":
        info["cold_retry"] = {"first_wall_s": time.monotonic() - t0}
        t0 = time.monotonic()
        plan, err = solve(fn, req)
    if outcome_code(plan, err) == ResourceLimitError.code:
        info["replace_worker"] = True       # a failed allocation, raised or Ipopt's own status
    if plan is None:
        return False, err, None, time.monotonic() - t0, info
    try:
        payload = json.dumps(plan, allow_nan=False).encode()
    except (TypeError, ValueError) as exc:
        return False, internal_error(exc), None, time.monotonic() - t0, info
    return True, payload, str(plan.get("status")), time.monotonic() - t0, info


def _call_task(req: dict, cache: dict) -> tuple:
    """One call task: ``(ok, value | error dict, seconds)``."""
    t0 = time.monotonic()
    try:
        fn = cache.get(req["call"]) or cache.setdefault(req["call"], resolve_target(req["call"], "call"))
        return True, fn(req.get("args")), time.monotonic() - t0
    except FFPlanError as exc:
        return False, exc.to_dict(), time.monotonic() - t0
    except Exception as exc:   # noqa: BLE001 - reported to the parent, the worker goes on
        if out_of_memory(exc):
            return False, resource_error(), time.monotonic() - t0
        return False, internal_error(exc), time.monotonic() - t0


def worker_main(conn, target: str, parent_pid: int, log_level: int, retry_cold_timeout: bool = False,
                memory_limit_mb: int | None = None) -> None:
    """Entry point of a worker process (module level: picklable for spawn).  After a
    ``RESOURCE_LIMIT`` answer (a raised failed allocation, or a plan failed with it, as when
    Ipopt reports ``Insufficient_Memory``) it exits (its heap may be fragmented): the pool
    starts a new one."""
    set_pdeathsig()
    set_memory_limit(memory_limit_mb)
    if os.getppid() != parent_pid:        # the parent died before prctl took effect
        os._exit(0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C is the parent's to handle
    logging.basicConfig(level=log_level, format=f"%(levelname)s worker[{os.getpid()}] %(name)s: %(message)s")
    try:
        fn = resolve_target(target)
    except FFPlanError as exc:
        conn.send(("fatal", f"cannot load worker target {target!r}: {exc}"))
        return
    conn.send(("ready", os.getpid()))
    first_plan = True
    calls: dict = {}
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None or os.getppid() != parent_pid:
            return
        tid, req = msg
        if "call" in req:
            ok, value, dt = _call_task(req, calls)
            out = ("value", tid, value, dt) if ok else ("result", tid, False, value, None, dt, {})
        else:
            out = ("result", tid, *_plan_task(fn, req, retry_cold_timeout and first_plan))
            first_plan = False
        try:
            conn.send(out)
        except (BrokenPipeError, OSError):
            return
        if out[0] == "result" and out[-1].get("replace_worker"):
            return
