"""Client of the ffplan Zenoh service: discovery, load balancing, fail-over.

Zenoh does not load-balance several queryables on one key, so the client
does (docs/service.md):

* **discovery** -- a liveliness subscriber on ``ffplan/nodes/*`` (with
  history) keeps the set of live nodes; a node's token disappears when it
  shuts down or its process dies;
* **choice** -- ``"least-loaded"`` (default) or ``"p2c"`` from the nodes'
  health figures, refreshed when older than ``health_max_age_s``, and this
  client's own outstanding requests (:mod:`ffplan.service.nodes`);
* **fail-over** -- a request goes to ``ffplan/nodes/<id>/plan`` of one node.
  When that node's token disappears, the query completes without a reply (Zenoh's
  timeout included), or the node stalls (a health probe sent while it holds a request
  gets no answer within ``stall_timeout_s``), the request is re-sent (same request id)
  to another live node; a node that answers ``BUSY`` is skipped in favour of another.
  Each request is resolved exactly once: a reply belonging to an abandoned attempt (or
  with a foreign request id) is discarded and counted in ``stats["discarded"]``;
  an error reply that is not an ffplan error object is ignored (``stats["ignored"]``);
* **no waiting for strangers** -- plan queries go to the nodes' *complete* queryables
  (``QueryTarget.ALL_COMPLETE``) without reply consolidation, so another queryable on
  ``ffplan/**`` neither receives the request nor holds the node's answer back;
* **trust** -- with ``verify=True`` every plan is checked on the client side
  (:func:`ffplan.service.trust.verify_received_plan`: schema, problem, shipped robot, the
  independent replay); a plan that fails is ``VERIFICATION_FAILED`` and the request goes to
  another node.

Request state is guarded by one lock: :meth:`PlanClient.submit` sends the first
query from the caller's thread and the Zenoh reply callback resolves the future
directly (no thread hand-over on the hot path); fail-over and BUSY re-sends and
the housekeeping (discovery and guard timeouts) run in a driver thread.
:meth:`PlanClient.submit` returns a :class:`concurrent.futures.Future`
(so many requests can be in flight from one thread); :meth:`PlanClient.plan`
blocks.  Errors are raised as the typed :mod:`ffplan.planner.errors` classes of the
reply's error code (``UNAVAILABLE`` when no node could answer).
"""
from __future__ import annotations

import collections
import json
import logging
import queue
import random
import threading
import time
import uuid
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import zenoh

from ffplan.planner.errors import (
    FFPlanError,
    InvalidRequestError,
    PlanTimeoutError,
    PlanVerificationError,
    ServiceUnavailableError,
)
from ffplan.service import protocol
from ffplan.service.nodes import DEFAULT_TIMEOUT_S, STRATEGIES, NodeView, fetch_health
from ffplan.service.requests import PendingRequest, ServiceReply
from ffplan.service.trust import verify_received_plan
from ffplan.service.zconfig import client_config

log = logging.getLogger(__name__)

REPLY_SLACK_S = 2.0          # [s] a Zenoh query waits timeout_s plus this for the node's answer
TICK_S = 0.1                 # [s] driver housekeeping period
STALL_AFTER_S = 1.0          # [s] a node holding a request this long without answering is probed
STALL_TIMEOUT_S = 1.5        # [s] a probed node that does not answer its health in this time has stalled
HEALTH_WAIT_S = 0.5          # [s] the health refresh before a submit waits at most this


ZENOH_TIMEOUT = b"Timeout"   # the payload of the error reply Zenoh itself gives a query that timed out


def _is_error_reply(data: bytes) -> bool:
    """Whether ``data`` is an ffplan ``reply_err`` payload ``{"error": {"code": str, ...}, ...}``."""
    try:
        d = json.loads(data)
    except ValueError:
        return False
    return isinstance(d, dict) and isinstance(d.get("error"), dict) and isinstance(d["error"].get("code"), str)


def _request_of(payload: bytes) -> dict | None:
    """The request dict a payload holds (None when it is not one: the match check is skipped)."""
    try:
        d = json.loads(payload)
    except (ValueError, TypeError):
        return None
    return d if isinstance(d, dict) else None


class PlanClient:
    """Send plan requests to the live ffplan nodes, with load balancing and fail-over.

    Args:
        conf: a Zenoh config (default :func:`client_config` from ``connect`` / ``config_file``).
        connect: endpoint(s) to connect to when ``conf`` is not given.
        config_file: a Zenoh JSON5 config file (credentials, TLS) when ``conf`` is not given.
        session: use this open session instead (not closed by :meth:`close`).
        strategy: ``"least-loaded"`` or ``"p2c"``.
        max_attempts: nodes tried per request (fail-over and BUSY retries included).
        health_max_age_s: health figures older than this are refreshed before a submit [s].
        discovery_timeout_s: how long a request waits for a first live node [s].
        reply_slack_s: a Zenoh query waits ``timeout_s`` plus this [s].
        seed: seed of the node-choice tie-breaks (reproducible tests).
        verify: check every plan on the client side before accepting it (:mod:`ffplan.service.trust`).
        stall_after_s: probe a node that holds a request unanswered for this long [s].
        stall_timeout_s: a probed node that does not answer within this has stalled: fail over [s].
    """

    def __init__(self, conf: zenoh.Config | None = None, *, connect: list[str] | str | None = None,
                 config_file: str | Path | None = None, session: zenoh.Session | None = None,
                 strategy: str = "least-loaded", max_attempts: int = 3, health_max_age_s: float = 0.5,
                 discovery_timeout_s: float = 5.0, reply_slack_s: float = REPLY_SLACK_S,
                 seed: int | None = None, verify: bool = False, stall_after_s: float = STALL_AFTER_S,
                 stall_timeout_s: float = STALL_TIMEOUT_S):
        if strategy not in STRATEGIES:
            raise InvalidRequestError("unknown node-choice strategy", field="strategy", value=strategy,
                                      allowed=", ".join(STRATEGIES))
        if not isinstance(max_attempts, int) or max_attempts < 1:
            raise InvalidRequestError("max_attempts must be >= 1", field="max_attempts", value=max_attempts)
        self.strategy = strategy
        self.max_attempts = max_attempts
        self.health_max_age_s = health_max_age_s
        self.discovery_timeout_s = discovery_timeout_s
        self.reply_slack_s = reply_slack_s
        self.verify = bool(verify)
        self.stall_after_s = stall_after_s
        self.stall_timeout_s = stall_timeout_s
        self._own_session = session is None
        if session is None:
            conf = conf if conf is not None else client_config(connect=connect, config_file=config_file)
            try:
                session = zenoh.open(conf)
            except zenoh.ZError as exc:
                raise ServiceUnavailableError(f"cannot open a zenoh session: {exc}", field="--connect") from None
        self._session = session
        self._lock = threading.RLock()            # all request state; callbacks and the driver take it
        self._nodes = NodeView(self._lock, strategy, random.Random(seed))
        self._pending: dict[str, PendingRequest] = {}
        self._where: dict[str, str | None] = {}
        self._events: queue.Queue = queue.Queue()
        self._closed = False
        self._probing: set[str] = set()          # nodes with a stall probe in flight
        self._seen: dict[str, float] = {}         # node -> time.monotonic() it last answered a probe
        self._verifier = ThreadPoolExecutor(1, thread_name_prefix="ffplan-verify") if verify else None
        self.stats: collections.Counter = collections.Counter()
        self._driver = threading.Thread(target=self._run, name="ffplan-client", daemon=True)
        self._driver.start()
        self._sub = self._session.liveliness().declare_subscriber(
            f"{protocol.KEY_NODES}/*", self._on_liveliness, history=True)

    # --- public -------------------------------------------------------------------------
    def close(self) -> None:
        """Fail what is pending (UNAVAILABLE), stop the driver, close the session if owned."""
        if self._closed:
            return
        self._closed = True
        self._events.put(("stop",))
        self._driver.join(5.0)
        if self._verifier is not None:
            self._verifier.shutdown(wait=True, cancel_futures=True)
        try:
            self._sub.undeclare()
        except zenoh.ZError:
            pass
        if self._own_session:
            try:
                self._session.close()
            except zenoh.ZError:
                pass

    def __enter__(self) -> "PlanClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def session(self) -> zenoh.Session:
        return self._session

    def nodes(self) -> list[str]:
        """Ids of the nodes whose liveliness token is present (sorted)."""
        with self._lock:
            return sorted(self._nodes.live)

    def in_flight(self) -> dict[str, str | None]:
        """``{request id: node currently asked (None while waiting for a node)}`` of unanswered requests."""
        with self._lock:
            return dict(self._where)

    def wait_for_nodes(self, n: int = 1, timeout_s: float = 5.0) -> list[str]:
        """Block until at least ``n`` nodes are live (or the timeout); returns the live ids."""
        return self._nodes.wait_for(n, time.monotonic() + timeout_s, time.monotonic)

    def health(self, timeout_s: float = 1.0) -> dict[str, dict]:
        """``{node id: health dict}`` of the nodes that answer ``ffplan/nodes/*/health``.

        Returns once every live node answered, else after ``timeout_s`` [s]; live nodes that did
        not answer by the end of the query are marked unresponsive (chosen last).  Malformed
        health is ignored for the choice (logged once per node).
        """
        with self._lock:
            live = set(self._nodes.live)
            expect = live - set(self._nodes.unresponsive)
        return self._fetch_health(timeout_s, live, expect)

    def _fetch_health(self, timeout_s: float, live: set, expect: set) -> dict[str, dict]:
        asked = time.monotonic()

        def on_reply(node: str, h) -> None:
            with self._lock:
                self._nodes.record_one(node, h)

        def on_done(answered: set) -> None:
            with self._lock:
                for node in (live & self._nodes.live) - answered:
                    self._nodes.mark_unresponsive(node, asked)

        out = fetch_health(self._session, timeout_s, expect=expect, on_reply=on_reply, on_done=on_done)
        with self._lock:
            self._nodes.health_t = asked
        return out

    def problems(self, timeout_s: float = 2.0) -> list[dict]:
        """The shipped problems ``[{"name", "description"}]`` as a node lists them."""
        for r in self._session.get(protocol.KEY_PROBLEMS, timeout=timeout_s,
                                   consolidation=zenoh.ConsolidationMode.NONE):
            if r.ok is not None:
                try:
                    out = json.loads(r.ok.payload.to_bytes())
                except ValueError:
                    continue
                if isinstance(out, list):
                    return out
        raise ServiceUnavailableError("no node answered ffplan/problems", field="ffplan/problems")

    def submit(self, problem: str | dict, overrides: dict | None = None, *, timeout_s: float | None = None,
               request_id: str | None = None, seed: int | None = None, warm_start: bool = True,
               node: str | None = None) -> Future:
        """Send one plan request; returns a Future of :class:`ServiceReply`.

        The future's exception is the typed error of the reply's code, or
        :class:`ServiceUnavailableError` when no node could answer.  Future
        callbacks run in a Zenoh callback or the client's driver thread with the
        client's lock held: keep them short.
        """
        if self._closed:
            raise ServiceUnavailableError("client is closed")
        rid = request_id or uuid.uuid4().hex
        try:
            payload = protocol.encode_request(problem, overrides, timeout_s=timeout_s, request_id=rid,
                                              seed=seed, warm_start=warm_start)
        except (TypeError, ValueError) as exc:
            raise InvalidRequestError(f"request is not JSON-serialisable: {exc}", field="overrides") from None
        if time.monotonic() - self._nodes.health_t > self.health_max_age_s and self.nodes():
            try:
                self.health(timeout_s=HEALTH_WAIT_S)
            except zenoh.ZError as exc:
                log.debug("health refresh failed: %s", exc)
        now = time.monotonic()
        fut: Future = Future()
        req = PendingRequest(rid=rid, payload=payload, timeout_s=timeout_s, future=fut, t0=now,
                             discover_until=now + self.discovery_timeout_s, pinned=node,
                             problem_name=problem if isinstance(problem, str) else None)
        t = timeout_s if timeout_s is not None else DEFAULT_TIMEOUT_S
        req.guard = req.discover_until + self.max_attempts * (t + self.reply_slack_s) + 1.0
        with self._lock:
            if rid in self._pending:
                raise InvalidRequestError("duplicate request id in flight", field="id", value=rid)
            self._pending[rid] = req
            self._where[rid] = None
            send = self._dispatch_locked(req)
        self._send(send)          # from this thread: no hand-over on the way out
        return fut

    def plan(self, problem: str | dict, overrides: dict | None = None, *, timeout_s: float | None = None,
             request_id: str | None = None, seed: int | None = None, warm_start: bool = True,
             node: str | None = None) -> ServiceReply:
        """Blocking :meth:`submit`: the :class:`ServiceReply`, or raises the typed error."""
        fut = self.submit(problem, overrides, timeout_s=timeout_s, request_id=request_id, seed=seed,
                          warm_start=warm_start, node=node)
        t = timeout_s if timeout_s is not None else DEFAULT_TIMEOUT_S
        limit = self.discovery_timeout_s + self.max_attempts * (t + self.reply_slack_s) + 5.0
        try:
            return fut.result(timeout=limit)
        except TimeoutError:
            raise PlanTimeoutError(f"no answer within {limit:.1f} s", field="timeout_s", value=timeout_s) from None

    # --- zenoh callbacks ------------------------------------------------------------------
    # They update the request state under the lock and resolve futures directly; anything that
    # needs a new query (fail-over, BUSY retry) is handed to the driver thread.
    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        node = protocol.node_id_from_key(str(sample.key_expr))
        if node is None:
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        sends = []
        with self._lock:
            if alive:
                self._nodes.join(node)
                for req in list(self._pending.values()):
                    if req.answered and not req.verifying:     # waiting for a node
                        sends.append(self._dispatch_locked(req))
            else:
                self._nodes.leave(node)
                for req in list(self._pending.values()):
                    if req.node == node and not req.answered:
                        sends.append(self._failover_locked(req, "node lost"))
        self._post_sends(sends)

    def _reply_cb(self, rid: str, attempt: int, key: str):
        def cb(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                if str(reply.ok.key_expr) != key:          # not the asked node's answer
                    with self._lock:
                        self.stats["discarded"] += 1
                    return
                att = reply.ok.attachment
                self._on_reply(rid, attempt, True, reply.ok.payload.to_bytes(),
                               att.to_bytes() if att is not None else None)
            else:
                self._on_reply(rid, attempt, False, reply.err.payload.to_bytes(), None)
        return cb

    def _done_cb(self, rid: str, attempt: int):
        def cb() -> None:
            with self._lock:
                req = self._pending.get(rid)
                if req is None or attempt != req.attempt or req.answered:
                    return
                # the query finished without an answer: the node vanished, stalled past Zenoh's
                # timeout, or its queryable is gone
                send = self._failover_locked(req, "timeout" if req.zenoh_timeout else "no reply")
            self._post_sends([send])
        return cb

    def _on_reply(self, rid: str, attempt: int, ok: bool, data: bytes, attachment: bytes | None) -> None:
        send = None
        with self._lock:
            req = self._pending.get(rid)
            if req is None or attempt != req.attempt or req.answered:
                self.stats["discarded"] += 1
                return
            if ok:
                info = protocol.parse_reply_info(attachment)
                if attachment is not None and info.get("id") != rid:
                    self.stats["discarded"] += 1
                    log.warning("reply for request %s carries id %r: discarded", rid, info.get("id"))
                    return
                try:
                    plan = json.loads(data)
                except ValueError:
                    plan = None
                self._close_attempt(req, "plan" if isinstance(plan, dict) else "malformed plan")
                if not isinstance(plan, dict) or plan.get("schema") != protocol.SCHEMA_PLAN:
                    self._resolve(req, exc=FFPlanError("node answered with something that is not a plan",
                                                       field="reply", value=data[:80]))
                    return
                result = ServiceReply(plan=plan, node=req.node, request_id=rid, attempts=list(req.attempts),
                                      elapsed_s=time.monotonic() - req.t0,
                                      server={k: info.get(k) for k in ("queued_s", "worker_s", "node_s")})
                if self._verifier is None:
                    self._resolve(req, result=result)
                else:
                    req.verifying = True
                    self._verifier.submit(self._verify, req, result)
                return
            if not _is_error_reply(data):
                # not an ffplan error object: Zenoh's own "Timeout" (the done callback fails over)
                # or a stranger's reply; neither resolves the request
                self.stats["ignored"] += 1
                if data == ZENOH_TIMEOUT:
                    req.zenoh_timeout = True
                return
            err = protocol.parse_error_payload(data)
            if err.get("id") not in (None, rid):
                self.stats["discarded"] += 1
                return
            code = err.get("code")
            self._close_attempt(req, code)
            exc = protocol.exception_from_error(err)
            if code == "BUSY" and req.pinned is None:
                self.stats["busy_retries"] += 1
                req.excluded.add(req.node)
                req.last_error = exc
                send = self._dispatch_locked(req)
            else:
                self._resolve(req, exc=exc)
        self._post_sends([send])

    # --- the driver thread: re-sends and housekeeping ------------------------------------
    def _post_sends(self, sends) -> None:
        for snd in sends:
            if snd is not None:
                self._events.put(("send", snd))

    def _run(self) -> None:
        while True:
            try:
                ev = self._events.get(timeout=TICK_S)
            except queue.Empty:
                ev = ("tick",)
            try:
                if ev[0] == "stop":
                    break
                if ev[0] == "send":
                    self._send(ev[1])
                elif ev[0] == "probe":
                    self._probe(ev[1])
                elif ev[0] == "reply":            # (tests inject replies this way)
                    self._on_reply(*ev[1:])
                self._tick()
            except Exception:   # noqa: BLE001 - the driver must keep running
                log.exception("client driver error on %s", ev[0])
        with self._lock:
            for req in list(self._pending.values()):
                self._resolve(req, exc=ServiceUnavailableError("client closed before the answer"))

    def _verify(self, req: PendingRequest, result: ServiceReply) -> None:
        """Verifier thread: check the plan (no lock held), then resolve or fail over."""
        try:
            verify_received_plan(result.plan, req.problem_name, _request_of(req.payload))
            exc = None
        except PlanVerificationError as e:
            exc = e
        except Exception as e:   # noqa: BLE001 - a check that crashes rejects the plan, never the client
            exc = PlanVerificationError(f"received plan could not be checked: {type(e).__name__}: {e}")
        with self._lock:
            if req.rid not in self._pending:
                return
            req.verifying = False
            if exc is None:
                self.stats["verified"] += 1
                self._resolve(req, result=result)
                return
            self.stats["rejected"] += 1
            log.warning("request %s: plan from node %s rejected: %s", req.rid, result.node, exc)
            if req.attempts:
                req.attempts[-1]["outcome"] = exc.code
            req.excluded.add(result.node)
            req.last_error = exc
            send = None if req.pinned is not None else self._dispatch_locked(req)
            if req.pinned is not None:
                self._resolve(req, exc=exc)
        self._post_sends([send])

    def _probe_stalls(self, now: float) -> None:
        """Probe the health of nodes that hold a request unanswered for ``stall_after_s`` (lock held)."""
        for req in self._pending.values():
            node = req.node
            if (req.answered or node is None or node in self._probing or now - req.sent_t < self.stall_after_s
                    or now - self._seen.get(node, -float("inf")) < self.stall_after_s):
                continue
            self._probing.add(node)
            self._events.put(("probe", node))

    def _probe(self, node: str) -> None:
        """Driver thread: one health query to ``node``; no answer in time -> it stalled."""
        answered = threading.Event()

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None and str(reply.ok.key_expr) == protocol.node_health_key(node):
                answered.set()

        def on_done() -> None:
            sends = []
            with self._lock:
                self._probing.discard(node)
                if answered.is_set():
                    self._seen[node] = time.monotonic()
                    return
                self.stats["stalls"] += 1
                self._nodes.mark_unresponsive(node, time.monotonic())
                for req in list(self._pending.values()):
                    if req.node == node and not req.answered:
                        sends.append(self._failover_locked(req, "stalled"))
            self._post_sends(sends)

        try:
            self._session.get(protocol.node_health_key(node), zenoh.handlers.Callback(on_reply, on_done),
                              target=zenoh.QueryTarget.ALL_COMPLETE, consolidation=zenoh.ConsolidationMode.NONE,
                              timeout=self.stall_timeout_s)
        except zenoh.ZError as exc:
            log.debug("stall probe of %s failed: %s", node, exc)
            with self._lock:
                self._probing.discard(node)

    def _tick(self) -> None:
        now = time.monotonic()
        sends = []
        with self._lock:
            self._probe_stalls(now)
            for req in list(self._pending.values()):
                if req.verifying:
                    continue
                if req.answered and now >= req.discover_until:
                    sends.append(self._dispatch_locked(req))     # gives up when there is still no node
                elif now >= req.guard:
                    self._close_attempt(req, "guard timeout")
                    self._resolve(req, exc=PlanTimeoutError("no answer from the service in time",
                                                            field="timeout_s", value=req.timeout_s))
        for snd in sends:
            self._send(snd)

    def _send(self, snd) -> None:
        """Issue the Zenoh query of one attempt ``(req, node, attempt, wait_s)`` (no lock held)."""
        if snd is None:
            return
        req, node, attempt, wait_s = snd
        try:
            key = protocol.node_plan_key(node)
            # the node's complete queryable only, and every reply as it comes (no consolidation):
            # another queryable on ffplan/** neither sees the request nor delays the answer
            self._session.get(key, zenoh.handlers.Callback(self._reply_cb(req.rid, attempt, key),
                                                           self._done_cb(req.rid, attempt)),
                              payload=req.payload, encoding=zenoh.Encoding.APPLICATION_JSON, timeout=wait_s,
                              target=zenoh.QueryTarget.ALL_COMPLETE, consolidation=zenoh.ConsolidationMode.NONE)
        except zenoh.ZError as exc:
            with self._lock:
                if req.rid not in self._pending or req.attempt != attempt or req.answered:
                    return
                self._close_attempt(req, f"send failed: {exc}")
                req.excluded.add(node)
                req.last_error = ServiceUnavailableError(f"cannot query node {node}: {exc}")
                nxt = self._dispatch_locked(req)
            self._send(nxt)

    # --- state helpers (caller holds the lock) -------------------------------------------
    def _close_attempt(self, req: PendingRequest, outcome: str | None) -> None:
        if req.node is not None and not req.answered:
            req.attempts.append({"node": req.node, "outcome": outcome})
            self._nodes.release(req.node)
        req.answered = True

    def _failover_locked(self, req: PendingRequest, why: str):
        self.stats["failovers"] += 1
        log.info("request %s: node %s %s; failing over", req.rid, req.node, why)
        self._close_attempt(req, why)
        req.excluded.add(req.node)
        req.last_error = ServiceUnavailableError(f"node {req.node}: {why}")
        if req.pinned is not None:
            self._resolve(req, exc=req.last_error)
            return None
        return self._dispatch_locked(req)

    def _resolve(self, req: PendingRequest, result: ServiceReply | None = None,
                 exc: BaseException | None = None) -> None:
        """Resolve a request's future -- the one place it happens, so at most once."""
        if self._pending.pop(req.rid, None) is None:
            return
        self._where.pop(req.rid, None)
        if not req.answered:
            self._close_attempt(req, "abandoned")
        if req.future.done():        # cannot happen: a request leaves _pending only here
            log.error("request %s resolved twice", req.rid)
            return
        if exc is not None:
            self.stats["errors"] += 1
            req.future.set_exception(exc)
        else:
            self.stats["answered"] += 1
            req.future.set_result(result)

    def _dispatch_locked(self, req: PendingRequest):
        """Open the next attempt of ``req`` (returns what :meth:`_send` needs), wait, or fail it."""
        if req.rid not in self._pending:
            return None
        if req.attempt >= self.max_attempts:
            self._resolve(req, exc=req.last_error or ServiceUnavailableError("no node answered"))
            return None
        node = self._nodes.choose(req.excluded, req.pinned)
        if node is None:
            live = self._nodes.live
            waiting_for = (not live) if req.pinned is None else \
                (req.pinned not in live and req.pinned not in req.excluded)
            if waiting_for and time.monotonic() < req.discover_until:
                return None                       # wait: a liveliness PUT or a tick retries
            if req.last_error is not None:
                self._resolve(req, exc=req.last_error)
            else:
                where = f"node {req.pinned}" if req.pinned else "ffplan node"
                self._resolve(req, exc=ServiceUnavailableError(
                    f"no live {where} found within {self.discovery_timeout_s:g} s", field="--connect",
                    hint="is `ffplan serve` running, and reachable with these credentials?"))
            return None
        req.attempt += 1
        req.node = node
        req.answered = False
        req.zenoh_timeout = False
        req.sent_t = time.monotonic()
        self._nodes.take(node)
        self._where[req.rid] = node
        t = req.timeout_s if req.timeout_s is not None else self._nodes.timeout_default(node)
        return (req, node, req.attempt, t + self.reply_slack_s)
