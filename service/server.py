"""``ffplan serve``: a planning node on Zenoh (docs/service.md).

A node opens one Zenoh session (an embedded peer listening on
``tcp/127.0.0.1:7447`` by default, multicast scouting off), starts a
:class:`~ffplan.planner.pool.WorkerPool` and, once every worker is ready, declares:

==============================  ==========================================================
``ffplan/plan``                 plan request -> plan JSON or ``reply_err`` (shared by all nodes:
                                the node chosen by rendezvous hashing answers, see ``_designated``)
``ffplan/nodes/<id>/plan``      the same, on this node only (what :class:`~ffplan.service.client.PlanClient` uses)
``ffplan/problems``             JSON list ``[{"name", "description"}]``
``ffplan/health``               JSON load figures (also ``ffplan/nodes/<id>/health``)
``ffplan/nodes/<id>``           liveliness token: present while the node serves
==============================  ==========================================================

The queryable callbacks never solve: a plan callback parses the payload
(:func:`ffplan.service.protocol.parse_plan_request`) and, when the workers run the planner,
validates the problem (:func:`ffplan.planner.problem.loading.load_problem`, about 1 ms), then
either replies at once (``INVALID_REQUEST``, ``UNKNOWN_PROBLEM``, ``INVALID_PROBLEM``,
``UNREACHABLE_GOAL``, ``BUSY``) or hands the request to the pool; the pool's dispatcher thread replies when the worker is done or the
deadline passed.  Every query is answered exactly once and then dropped
(:class:`ffplan.service.responder.Responder`).

With ``warm`` the node plans the named shipped problems once per worker after its queryables
are declared and before its liveliness token: ``ffplan/health`` says ``state: "warming"``, then
``"ready"``.  The per-node queryables are declared *complete*, so a client's ``ALL_COMPLETE``
query reaches them and not another queryable on ``ffplan/**``.

Shutdown (:meth:`PlanNode.close`, SIGTERM / Ctrl-C under :func:`serve`): new
plan requests get ``BUSY`` ("shutting down"), queued and running solves are
answered (or failed with ``BUSY`` after the grace period), the liveliness token
and queryables are undeclared and the session is closed.
"""
from __future__ import annotations

import collections
import hashlib
import json
import logging
import os
import signal
import threading
import time
from typing import Callable

import zenoh

from ffplan import __version__
from ffplan.planner.errors import (
    AddressInUseError,
    BusyError,
    FFPlanError,
    InvalidRequestError,
    UnknownProblemError,
)

from ffplan.planner.ocp import compiled
from ffplan.planner.pool import DEFAULT_TARGET, TaskResult, WorkerPool
from ffplan.planner.problem.loading import list_problems, load_problem
from ffplan.service import protocol
from ffplan.service.responder import JSON, Responder

log = logging.getLogger(__name__)


def _compiling() -> int | None:
    """Background compiles of derivatives under way on this machine (None: the cache folder
    cannot be read)."""
    try:
        return compiled.jobs_under_way()
    except OSError:
        return None

DEFAULT_TIMEOUT_S = 60.0        # [s] timeout_s when a request gives none
DEFAULT_TIMEOUT_MAX_S = 600.0   # [s] largest timeout_s accepted
DEFAULT_QUEUE = 16
DEFAULT_GRACE_S = 30.0          # [s] shutdown: how long in-flight solves may still finish
READY_WAIT_S = 180.0            # [s] how long start() waits for the workers' imports
WARM_WAIT_S = 600.0             # [s] how long start() waits for the warm-up plans


ADDRESS_IN_USE_MARKS = ("Address already in use", "os error 98", "AddrInUse")


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """``zenoh.open(conf)``; a listen port held by another process is :class:`AddressInUseError`,
    any other refusal :class:`InvalidRequestError` (both name the flags)."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        text = str(exc)
        if any(m in text for m in ADDRESS_IN_USE_MARKS):
            listen = conf.get_json("listen/endpoints")
            raise AddressInUseError(f"the listen address is in use by another process: {text.split(' at /')[0]}",
                                    field="--listen", value=json.loads(listen),
                                    hint="stop the other node, or pick another port with --listen") from None
        raise InvalidRequestError(f"cannot open the zenoh session: {text}", field="--listen/--connect/--config",
                                  allowed="endpoints like tcp/127.0.0.1:7447 and a valid Zenoh config") from None


class PlanNode:
    """One planning node: a Zenoh session, a worker pool and the ffplan keys.

    Args:
        conf: the Zenoh config (:func:`ffplan.service.zconfig.build_config`).
        node_id: the node's id in ``ffplan/nodes/<id>`` (default: the Zenoh session id).
        workers: worker processes (default ``os.cpu_count()``).
        queue: maximum waiting requests; more get ``BUSY`` at once.
        timeout_default: ``timeout_s`` [s] for requests that give none.
        timeout_max: largest ``timeout_s`` [s] accepted (larger: ``INVALID_REQUEST``).
        target: the solve function ``"module:function"`` run by the workers.
        max_request_bytes: request payload size limit [bytes].
        allow_robot_files: accept robot tables with URDF paths in requests.
        max_tasks_per_worker: recycle workers after this many solves (None: never).
        warm: shipped problems to plan once per worker before the node announces itself (its
            liveliness token); ``["all"]``: every shipped problem; None: no warm-up.
        warm_timeout_s: the warm-up stops waiting after this [s] (the node starts anyway).
        prevalidate: load and validate each request's problem in the node before queueing it, so
            invalid problems are answered at once without a worker (default: when ``target`` is
            the planner; a scripted target takes other keys).
    """

    def __init__(self, conf: zenoh.Config, *, node_id: str | None = None, workers: int | None = None,
                 queue: int = DEFAULT_QUEUE, timeout_default: float = DEFAULT_TIMEOUT_S,
                 timeout_max: float = DEFAULT_TIMEOUT_MAX_S, target: str = DEFAULT_TARGET,
                 max_request_bytes: int = protocol.MAX_REQUEST_BYTES, allow_robot_files: bool = False,
                 max_tasks_per_worker: int | None = None, worker_log_level: int = logging.WARNING,
                 warm: list[str] | None = None, warm_timeout_s: float = WARM_WAIT_S,
                 prevalidate: bool | None = None):
        if node_id is not None and not protocol.NODE_ID_RE.match(node_id):
            raise InvalidRequestError("invalid node id", field="--node-id", value=node_id,
                                      allowed="1-64 of letters, digits, '_', '.', '-' (starting alphanumeric)")
        for name, v in (("--timeout-default", timeout_default), ("--timeout-max", timeout_max)):
            if not (isinstance(v, (int, float)) and v > 0 and v < float("inf")):
                raise InvalidRequestError(f"{name} must be a positive number of seconds", field=name, value=v)
        if timeout_default > timeout_max:
            raise InvalidRequestError("--timeout-default exceeds --timeout-max", field="--timeout-default",
                                      value=timeout_default, allowed=f"<= {timeout_max:g} s")
        if not isinstance(max_request_bytes, int) or max_request_bytes < 64:
            raise InvalidRequestError("max request size too small", field="--max-request-bytes",
                                      value=max_request_bytes, allowed=">= 64 bytes")
        self.conf = conf
        self._node_id = node_id
        self.timeout_default = float(timeout_default)
        self.timeout_max = float(timeout_max)
        self.max_request_bytes = max_request_bytes
        self.allow_robot_files = allow_robot_files
        self.prevalidate = (target == DEFAULT_TARGET) if prevalidate is None else bool(prevalidate)
        self._warm_names = list(warm) if warm else []
        self.warm_timeout_s = float(warm_timeout_s)
        self._warm: dict[str, str] = {}        # "<problem>" -> outcome of its warm-up plans
        self._state = "starting"               # starting -> warming -> ready -> draining
        self.pool = WorkerPool(workers or os.cpu_count() or 1, target=target, queue_size=queue,
                               max_tasks_per_worker=max_tasks_per_worker, log_level=worker_log_level)
        self._session: zenoh.Session | None = None
        self._entities: list = []
        self._token = None
        self._draining = False
        self._closed = False
        self._lock = threading.Lock()
        self._counts: collections.Counter = collections.Counter()
        self._errors: collections.Counter = collections.Counter()
        self._in_flight = 0
        self._t_start = time.monotonic()
        self._problems: list[dict] = []
        self._problem_names: frozenset[str] = frozenset()
        self._peers: set[str] = set()          # live nodes (liveliness), this one included

    # --- lifecycle ----------------------------------------------------------------------
    @property
    def node_id(self) -> str:
        if self._node_id is None:
            raise FFPlanError("node not started")
        return self._node_id

    @property
    def session(self) -> zenoh.Session | None:
        return self._session

    def start(self, ready_timeout_s: float = READY_WAIT_S) -> "PlanNode":
        """Start workers, open the session, wait for the workers, declare the keys."""
        self._problems = [{"name": n, "description": d} for n, d in list_problems()]
        self._problem_names = frozenset(p["name"] for p in self._problems)
        self._session = open_session(self.conf)          # before the workers: a taken port fails fast
        try:
            self.pool.start()
            if self._node_id is None:
                self._node_id = str(self._session.zid())
            if not self.pool.wait_ready(ready_timeout_s):
                raise FFPlanError(f"workers not ready after {ready_timeout_s:g} s"
                                  + (f": {self.pool.fatal}" if self.pool.fatal else ""), field="--target",
                                  value=self.pool.target)
            s, nid = self._session, self._node_id
            decl = s.declare_queryable
            self._entities = [
                decl(protocol.KEY_PLAN, self._plan_callback(protocol.KEY_PLAN)),
                # complete: a client's ALL_COMPLETE query reaches this node, not other queryables on ffplan/**
                decl(protocol.node_plan_key(nid), self._plan_callback(protocol.node_plan_key(nid)), complete=True),
                decl(protocol.KEY_PROBLEMS, self._on_problems),
                decl(protocol.KEY_HEALTH, self._health_callback(protocol.KEY_HEALTH)),
                decl(protocol.node_health_key(nid), self._health_callback(protocol.node_health_key(nid)),
                     complete=True),
            ]
            with self._lock:
                self._peers.add(nid)
            self._entities.append(s.liveliness().declare_subscriber(
                f"{protocol.KEY_NODES}/*", self._on_peer, history=True))
            self._warm_up()                        # health answers "warming" meanwhile; no token yet
            self._state = "ready"
            self._token = s.liveliness().declare_token(protocol.node_token_key(nid))
        except BaseException:
            self.close(grace_s=0.0)
            raise
        self._t_start = time.monotonic()
        log.info("node %s ready: %d workers, queue %d", self._node_id, self.pool.n_workers, self.pool.queue_size)
        return self

    def close(self, grace_s: float = DEFAULT_GRACE_S) -> None:
        """Stop taking work, answer or fail what is in flight, undeclare everything, close the session."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._draining = True
            self._state = "draining"
        log.info("node %s shutting down (grace %.1f s)", self._node_id, grace_s)
        self.pool.shutdown(grace_s=grace_s)      # every in-flight query is answered by now
        for e in [self._token] + self._entities[::-1]:
            if e is None:
                continue
            try:
                e.undeclare()
            except zenoh.ZError:
                pass
        self._token, self._entities = None, []
        if self._session is not None:
            try:
                self._session.close()
            except zenoh.ZError as exc:
                log.warning("closing the session: %s", exc)
            self._session = None

    def __enter__(self) -> "PlanNode":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- warm-up ----------------------------------------------------------------------
    def _warm_up(self) -> None:
        """Plan each warm problem once per worker (at most ``workers`` at a time), before the token.

        The workers build and cache the problems' analyses and NLPs, so the first requests do not
        pay for them.  ``health.warm`` records ``{problem: "solved" | "failed" | <error code>}``.
        """
        names = [n for n, _ in list_problems()] if self._warm_names == ["all"] else self._warm_names
        if not names:
            return
        unknown = sorted(set(names) - self._problem_names)
        if unknown:
            raise UnknownProblemError(f"cannot warm unknown problems {unknown}", field="--warm", value=unknown,
                                      allowed=", ".join(sorted(self._problem_names)))
        self._state = "warming"
        t0, n = time.monotonic(), self.pool.n_workers
        slots, done = threading.Semaphore(n), threading.Semaphore(0)
        tasks = [name for name in names for _ in range(n)]

        def finished(name: str, res: TaskResult) -> None:
            outcome = (res.status or "solved") if res.ok else (res.code or "INTERNAL")
            with self._lock:
                prev = self._warm.get(name)
                self._warm[name] = outcome if prev in (None, outcome) else f"{prev}/{outcome}"
            slots.release()
            done.release()

        end = t0 + self.warm_timeout_s
        for i, name in enumerate(tasks):
            if not slots.acquire(timeout=max(0.0, end - time.monotonic())):
                break
            task = {"problem": name, "overrides": None, "seed": None, "warm_start": True,
                    "timeout_s": self.warm_timeout_s, "id": f"warm-{i}", "budget_from_deadline": False}
            try:        # the warm-up's own deadline: a cold spatial build takes minutes, not timeout_s
                self.pool.submit(task, end, lambda res, name=name: finished(name, res))
            except BusyError:          # requests queued meanwhile filled the queue: they warm it too
                with self._lock:
                    self._warm.setdefault(name, "BUSY")
                slots.release()
                done.release()
        for _ in range(len(tasks)):
            if not done.acquire(timeout=max(0.0, end - time.monotonic())):
                log.warning("warm-up not finished after %.0f s: the node starts anyway", self.warm_timeout_s)
                break
        log.info("warm-up of %s on %d workers: %.1f s (%s)", ", ".join(names), n, time.monotonic() - t0, self._warm)

    # --- health -------------------------------------------------------------------------
    def health(self) -> dict:
        """The ``ffplan/health`` reply: version, workers, busy, queue, served, failed, ..."""
        st = self.pool.stats()
        with self._lock:
            c, errors, in_flight = dict(self._counts), dict(self._errors), self._in_flight
        return {
            "node": self._node_id, "version": __version__, "pid": os.getpid(),
            "workers": st["workers"], "ready": st["ready"], "busy": st["busy"],
            "queue": st["queue"], "queue_max": st["queue_max"], "in_flight": in_flight,
            "served": c.get("served", 0), "solved": c.get("solved", 0), "failed": c.get("failed", 0),
            "errors": errors, "timeouts": st["timeouts"], "restarts": st["restarts"],
            "crashes": st["crashes"], "worker_pids": st["worker_pids"], "draining": self._draining,
            "state": self._state, "warm": dict(self._warm), "compiling": _compiling(),
            "peers": sorted(self._peers), "shared_skipped": c.get("shared_skipped", 0),
            "timeout_default_s": self.timeout_default, "timeout_max_s": self.timeout_max,
            "max_request_bytes": self.max_request_bytes, "uptime_s": round(time.monotonic() - self._t_start, 3),
        }

    def _health_callback(self, key: str):
        def cb(query: zenoh.Query) -> None:
            with query:
                try:
                    query.reply(key, json.dumps(self.health()).encode(), encoding=JSON)
                except zenoh.ZError as exc:
                    log.warning("health reply failed: %s", exc)
        return cb

    def _on_problems(self, query: zenoh.Query) -> None:
        with query:
            try:
                query.reply(protocol.KEY_PROBLEMS, json.dumps(self._problems).encode(), encoding=JSON)
            except zenoh.ZError as exc:
                log.warning("problems reply failed: %s", exc)

    # --- plan ---------------------------------------------------------------------------
    def _answered(self, code: str | None) -> None:
        with self._lock:
            if code is None or code == "FAILED_PLAN":
                self._counts["served"] += 1
                self._counts["solved" if code is None else "failed_plans"] += 1
            else:
                self._counts["failed"] += 1
                self._errors[code] += 1

    def _plan_callback(self, key: str):
        def cb(query: zenoh.Query) -> None:
            if key == protocol.KEY_PLAN and not self._designated(query):
                query.drop()          # another node answers this one: no reply from here
                with self._lock:
                    self._counts["shared_skipped"] += 1
                return
            self._on_plan(query, key)
        return cb

    def _on_peer(self, sample: zenoh.Sample) -> None:
        node = protocol.node_id_from_key(str(sample.key_expr))
        if node is None or node == self._node_id:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._peers.add(node)
            else:
                self._peers.discard(node)

    def _designated(self, query: zenoh.Query) -> bool:
        """Whether this node answers a query on the shared key ``ffplan/plan``.

        Every node receives such a query; the one with the highest rendezvous
        hash of (node id, payload) among the live nodes answers, the others
        drop it unanswered -- so one request is solved once, not once per node.
        While nodes join or leave, two nodes (harmless) or none (the query ends
        without a reply; retry, or use :class:`~ffplan.service.client.PlanClient`) may
        answer.
        """
        with self._lock:
            peers = list(self._peers)
        if len(peers) <= 1:
            return True
        payload = query.payload
        digest = hashlib.blake2b(payload.to_bytes() if payload is not None else b"", digest_size=16).digest()
        best = max(peers, key=lambda n: hashlib.blake2b(n.encode() + digest, digest_size=8).digest())
        return best == self._node_id

    def _on_plan(self, query: zenoh.Query, key: str) -> None:
        """Parse and enqueue (or answer at once). Runs in a Zenoh callback thread: never solves."""
        r = Responder(query, key, self._answered)
        try:
            payload = query.payload
            if payload is not None and len(payload) > self.max_request_bytes:
                raise InvalidRequestError(f"request payload of {len(payload)} bytes is too large",
                                          field="payload", value=len(payload),
                                          allowed=f"at most {self.max_request_bytes} bytes")
            req = protocol.parse_plan_request(
                None if payload is None else payload.to_bytes(), problems=self._problem_names,
                timeout_max=self.timeout_max, max_bytes=self.max_request_bytes,
                allow_robot_files=self.allow_robot_files)
            r.request_id = req.id
            if self._draining:
                raise BusyError("node is shutting down", hint="send the request to another node")
            if self.prevalidate:
                self._validate(req)
            timeout = req.timeout_s if req.timeout_s is not None else self.timeout_default
            # an explicit timeout_s is the planner's time budget; without one the problem's own
            # solver.time_budget_s applies (as for `ffplan plan`) and timeout_default is the hard limit
            task = {"problem": req.problem, "overrides": req.overrides, "seed": req.seed,
                    "warm_start": req.warm_start, "timeout_s": timeout, "id": req.id,
                    "budget_from_deadline": req.timeout_s is not None}
            with self._lock:
                self._in_flight += 1
            try:
                self.pool.submit(task, r.t0 + timeout, lambda res: self._on_result(r, req, res))
            except BaseException:
                with self._lock:
                    self._in_flight -= 1
                raise
        except FFPlanError as exc:
            log.info("request %s on %s rejected: %s", r.request_id, key, exc.code)
            r.err(exc)
        except Exception as exc:   # noqa: BLE001 - a query must be answered whatever happened
            log.exception("unexpected error handling a plan query")
            r.err(exc)

    def _validate(self, req: protocol.PlanRequest) -> None:
        """Load and validate the request's problem here (about 1 ms): an invalid problem is answered
        at once and never takes a queue slot or a worker.  Only ffplan's typed errors are final; a
        crash of the check leaves the verdict to the worker."""
        try:
            load_problem(req.problem, req.overrides)
        except FFPlanError:
            raise
        except Exception as exc:   # noqa: BLE001 - the worker gives the authoritative answer
            log.debug("pre-validation of request %s failed (%s); queued for the worker", req.id, exc)

    def _on_result(self, r: Responder, req: protocol.PlanRequest, res: TaskResult) -> None:
        """Dispatcher thread: send the worker's answer."""
        with self._lock:
            self._in_flight -= 1
        if res.ok:
            r.ok(res.payload, res.status, {"node": self._node_id, "queued_s": round(res.queued_s, 6),
                                           "worker_s": None if res.worker_s is None else round(res.worker_s, 6)})
        else:
            r.err(res.error or {"code": "INTERNAL", "message": "no result"})
        log.info("request %s (%s) -> %s in %.3f s (queued %.3f s)", req.id,
                 req.problem if isinstance(req.problem, str) else "inline",
                 res.status if res.ok else res.code, time.monotonic() - r.t0, res.queued_s)


def serve(conf: zenoh.Config, *, stop: threading.Event | None = None, on_ready: Callable[[PlanNode], None] | None = None,
          grace_s: float = DEFAULT_GRACE_S, install_signals: bool = True, **node_kw) -> int:
    """Run a node until ``stop`` is set (or SIGTERM / SIGINT); returns the exit code 0.

    A second signal during shutdown cuts the grace period to zero.
    """
    stop = stop or threading.Event()
    hits = {"n": 0}
    node = PlanNode(conf, **node_kw)

    def handler(signum, _frame):        # no logging here: the handler may interrupt a logging call
        hits["n"] += 1
        hits["sig"] = signum
        stop.set()
        if hits["n"] > 1:
            node.pool.hurry()

    old = {}
    if install_signals and threading.current_thread() is threading.main_thread():
        for s in (signal.SIGTERM, signal.SIGINT):
            old[s] = signal.signal(s, handler)
    try:
        node.start()
        if on_ready is not None:
            on_ready(node)
        while not stop.wait(0.5):
            pass
        if "sig" in hits:
            log.info("signal %s received", signal.Signals(hits["sig"]).name)
    finally:
        node.close(grace_s=grace_s if hits["n"] <= 1 else 0.0)
        for s, h in old.items():
            signal.signal(s, h)
    return 0
