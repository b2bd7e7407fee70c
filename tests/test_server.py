"""ffplan.service.server: the ffplan keys over real Zenoh sessions on 127.0.0.1.

In-process nodes (:class:`ffplan.service.server.PlanNode`) with the scripted solve
function (``tests/svc_fake_solver.py``) check the protocol, deadlines and
BUSY; a node running ``ffplan.planner.planning.session.plan`` checks that every shipped problem
comes back as the same plan as an in-process ``ffplan.planner.planning.session.plan``, replayable
from the JSON alone; an ``ffplan serve`` child process checks SIGTERM.
"""
from __future__ import annotations

import collections
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from ffplan.planner.errors import InvalidRequestError, UnknownProblemError
from ffplan.planner.ocp.compiled import LEVELS, compiler
from ffplan.planner.planning.session import plan as plan_in_process
from ffplan.planner.problem.loading import list_problems
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay
from ffplan.service import protocol as P
from ffplan.service.server import PlanNode
from ffplan.service.zconfig import build_config
from test_pool import pid_gone
from zenoh_util import (FAKE_TARGET, REPO, ServeProcess, child_env, client_config, free_port, malformed_requests,
                        node_config, wait_until)

N_MALFORMED = 200
SEED = 7
TIMEOUT_MAX = 30.0          # [s] node --timeout-max in these tests
DEADLINE_SLACK_S = 1.0      # [s] TIMEOUT must arrive within timeout_s plus this
PROMPT_S = 1.0              # [s] an immediate (error) reply must complete the query within this
TOL_EE_M = 1e-4             # [m] end point of the service plan vs the in-process plan
READY_S = 120.0


def ask(session, key, payload=None, timeout=10.0):
    """One get: ``([(kind, bytes, attachment)], seconds until the query completed)``."""
    t0 = time.monotonic()
    out = []
    for r in session.get(key, payload=payload, timeout=timeout):
        if r.ok is not None:
            att = r.ok.attachment
            out.append(("ok", r.ok.payload.to_bytes(), att.to_bytes() if att is not None else None))
        else:
            out.append(("err", r.err.payload.to_bytes(), None))
    return out, time.monotonic() - t0


def ask_plan(session, node_id, req: dict, timeout=10.0):
    return ask(session, P.node_plan_key(node_id), json.dumps(req).encode(), timeout)


def err_code(replies) -> str:
    assert len(replies) == 1, replies
    kind, data, _ = replies[0]
    assert kind == "err", data[:200]
    return P.parse_error_payload(data)["code"]


class NodeHarness:
    """An in-process PlanNode plus a client session connected to it."""

    def __init__(self, node_id, **kw):
        self.port = free_port()
        self.node = PlanNode(node_config(self.port), node_id=node_id, **kw).start(ready_timeout_s=READY_S)
        self.session = zenoh.open(client_config([self.port]))
        wait_until(lambda: [r for r in self.session.liveliness().get(P.node_token_key(node_id), timeout=1)
                            if r.ok is not None], 10, what="the node's liveliness token")

    def health(self) -> dict:
        replies, _ = ask(self.session, P.node_health_key(self.node.node_id), timeout=2)
        return json.loads(replies[0][1])

    def close(self):
        self.session.close()
        self.node.close(grace_s=0.0)


@pytest.fixture
def fake_node():
    h = NodeHarness("t-fake", workers=1, queue=2, target=FAKE_TARGET, timeout_default=10.0,
                    timeout_max=TIMEOUT_MAX)
    yield h
    h.close()


@pytest.fixture(scope="module")
def real_node():
    h = NodeHarness("t-real", workers=2, queue=8, timeout_default=120.0, timeout_max=300.0)
    yield h
    h.close()


# --- keys -------------------------------------------------------------------------------------
def test_problems_health_and_token(fake_node):
    replies, dt = ask(fake_node.session, P.KEY_PROBLEMS)
    assert len(replies) == 1 and replies[0][0] == "ok"
    listed = json.loads(replies[0][1])
    assert [(d["name"], d["description"]) for d in listed] == list_problems()
    for key in (P.KEY_HEALTH, P.node_health_key("t-fake")):
        replies, dt = ask(fake_node.session, key)
        h = json.loads(replies[0][1])
        assert h["node"] == "t-fake" and h["workers"] == 1 and h["ready"] == 1
        for k in ("version", "busy", "queue", "served", "failed"):
            assert k in h
        assert isinstance(h["compiling"], int) and h["compiling"] >= 0
        assert dt < PROMPT_S
    toks = [str(r.ok.key_expr) for r in fake_node.session.liveliness().get("ffplan/nodes/*", timeout=1)
            if r.ok is not None]
    assert toks == ["ffplan/nodes/t-fake"]


def test_plan_on_shared_and_node_keys_with_request_id(fake_node):
    req = {"problem": "planar3-reach", "id": "req-1", "seed": 3, "timeout_s": 5}
    for key in (P.KEY_PLAN, P.node_plan_key("t-fake")):
        replies, dt = ask(fake_node.session, key, json.dumps(req).encode())
        assert len(replies) == 1 and replies[0][0] == "ok"
        plan = json.loads(replies[0][1])
        assert plan["schema"] == "ffplan/plan@1" and plan["problem"] == "planar3-reach"
        assert plan["extra"]["seed"] == 3 and 0 < plan["extra"]["time_budget_s"] < 5
        info = P.parse_reply_info(replies[0][2])     # request id and timings in the attachment
        assert info["id"] == "req-1" and info["node"] == "t-fake"
        assert 0 <= info["queued_s"] <= info["node_s"] and 0 <= info["worker_s"] <= info["node_s"] < dt
        assert dt < PROMPT_S                       # the query was finalised (dropped) right after the reply
    # without timeout_s the planner keeps its own budget (the problem's), the node default is the hard limit
    replies, _ = ask_plan(fake_node.session, "t-fake", {"problem": "planar3-reach"})
    assert json.loads(replies[0][1])["extra"]["time_budget_s"] is None
    h = fake_node.health()
    assert h["served"] == 3 and h["failed"] == 0


def test_shared_key_with_two_nodes_is_solved_once():
    """Every node receives a query on ffplan/plan; exactly one (rendezvous hash) answers and solves it."""
    pa, pb = free_port(), free_port()
    a = PlanNode(node_config(pa), node_id="sh-a", workers=1, target=FAKE_TARGET).start(ready_timeout_s=READY_S)
    b = None
    try:
        b = PlanNode(node_config(pb, connect=[f"tcp/127.0.0.1:{pa}"]), node_id="sh-b", workers=1,
                     target=FAKE_TARGET).start(ready_timeout_s=READY_S)
        with zenoh.open(client_config([pa, pb])) as s:
            wait_until(lambda: a.health()["peers"] == b.health()["peers"] == ["sh-a", "sh-b"], 10,
                       what="the nodes to see each other")
            n = 20
            nodes = []
            for i in range(n):
                replies, _ = ask(s, P.KEY_PLAN, json.dumps({"problem": "planar3-reach", "seed": i}).encode())
                assert len(replies) == 1 and replies[0][0] == "ok", replies
                nodes.append(P.parse_reply_info(replies[0][2])["node"])
            ha, hb = a.health(), b.health()
            assert ha["served"] + hb["served"] == n                      # no request solved twice
            assert ha["served"] == nodes.count("sh-a") and hb["served"] == nodes.count("sh-b")
            assert ha["shared_skipped"] == hb["served"] and hb["shared_skipped"] == ha["served"]
            assert 0 < ha["served"] < n                                 # both take a share
    finally:
        for node in (b, a):
            if node is not None:
                node.close(grace_s=0.0)


def test_200_malformed_requests_then_a_valid_one(fake_node):
    rng = np.random.default_rng(SEED)
    cases = malformed_requests(rng, N_MALFORMED, max_bytes=P.MAX_REQUEST_BYTES, timeout_max=TIMEOUT_MAX)
    got = collections.Counter()
    wrong, slow = [], []
    for label, payload, code in cases:
        replies, dt = ask(fake_node.session, P.KEY_PLAN, payload, timeout=5)
        c = err_code(replies)
        got[c] += 1
        if c != code:
            wrong.append((label, code, c))
        if dt > PROMPT_S:
            slow.append((label, dt))
    assert not wrong, wrong[:5]
    assert not slow, slow[:5]
    h = fake_node.health()
    assert h["failed"] == N_MALFORMED and h["errors"] == dict(got) and h["served"] == 0
    assert h["restarts"] == 0 and h["ready"] == 1       # nothing reached (or hurt) a worker
    replies, _ = ask_plan(fake_node.session, "t-fake", {"problem": "planar3-reach"})
    assert replies[0][0] == "ok" and json.loads(replies[0][1])["status"] == "solved"


def test_timeout_kills_and_replaces_the_worker(fake_node):
    before = fake_node.health()
    timeout = 1.0
    replies, dt = ask_plan(fake_node.session, "t-fake",
                           {"problem": "planar3-reach", "timeout_s": timeout, "overrides": {"fake": {"hang": True}}})
    assert err_code(replies) == "TIMEOUT"
    assert timeout - 0.05 <= dt <= timeout + DEADLINE_SLACK_S, dt
    # answered at the deadline; the hung worker is killed after the pool's kill grace, then replaced
    h = wait_until(lambda: (lambda h: h if h["ready"] == 1 and h["restarts"] > before["restarts"] else None)(
        fake_node.health()), 30, what="the replacement worker")
    assert h["timeouts"] == before["timeouts"] + 1 and h["restarts"] == before["restarts"] + 1
    assert set(h["worker_pids"]).isdisjoint(before["worker_pids"])
    replies, _ = ask_plan(fake_node.session, "t-fake", {"problem": "planar3-reach"})
    assert replies[0][0] == "ok"


def test_full_queue_answers_busy_at_once(fake_node):
    s = fake_node.session
    done = collections.defaultdict(threading.Event)
    answers = {}

    def send(i, req):
        def cb(r):
            answers[i] = ("ok", None) if r.ok is not None else ("err", P.parse_error_payload(r.err.payload.to_bytes()))
        s.get(P.node_plan_key("t-fake"), zenoh.handlers.Callback(cb, done[i].set), payload=json.dumps(req).encode(),
              timeout=10)
    send(0, {"problem": "planar3-reach", "timeout_s": 1.5, "overrides": {"fake": {"hang": True}}})
    wait_until(lambda: fake_node.health()["busy"] == 1, 5, what="the worker to be busy")
    send(1, {"problem": "planar3-reach"})
    send(2, {"problem": "planar3-reach"})
    wait_until(lambda: fake_node.health()["queue"] == 2, 5, what="two waiting requests")
    t = time.monotonic()
    replies, dt = ask_plan(s, "t-fake", {"problem": "planar3-reach"})
    assert err_code(replies) == "BUSY" and dt < PROMPT_S
    for i in range(3):
        assert done[i].wait(10)
    assert answers[0][1]["code"] == "TIMEOUT"
    assert answers[1] == ("ok", None) and answers[2] == ("ok", None)   # the queue drained after the kill
    assert time.monotonic() - t < 10


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_answers_in_flight_then_exits_zero(sig):
    """SIGTERM or Ctrl-C (SIGINT): the running solve is answered, the node exits 0, no worker is left."""
    port = free_port()
    srv = ServeProcess(port, "--workers", "1", "--target", FAKE_TARGET, "--grace", "20", node_id="t-term")
    try:
        srv.wait_ready()
        with zenoh.open(client_config([port])) as s:
            wait_until(lambda: [r for r in s.liveliness().get("ffplan/nodes/t-term", timeout=1) if r.ok], 10,
                       what="the node's token")
            got, done = [], threading.Event()
            s.get(P.node_plan_key("t-term"), zenoh.handlers.Callback(got.append, done.set),
                  payload=json.dumps({"problem": "planar3-reach", "overrides": {"fake": {"sleep_s": 1.5}}}).encode(),
                  timeout=15)
            h = wait_until(lambda: (lambda r: json.loads(r[0][1]) if r and json.loads(r[0][1])["busy"] else None)(
                ask(s, P.node_health_key("t-term"), timeout=1)[0]), 5, what="the solve to start")
            workers = h["worker_pids"]
            srv.signal(sig)
            assert done.wait(15)
            assert len(got) == 1 and got[0].ok is not None
            assert json.loads(got[0].ok.payload.to_bytes())["status"] == "solved"
            rc = srv.proc.wait(20)
            assert rc == 0, "".join(srv.stderr)
            wait_until(lambda: not [r for r in s.liveliness().get("ffplan/nodes/t-term", timeout=1) if r.ok], 5,
                       what="the token to disappear")
        assert all(pid_gone(p) for p in workers)
        assert any("stopped" in line for line in srv.stdout)
    finally:
        srv.stop()


def test_bad_node_options():
    with pytest.raises(InvalidRequestError):
        PlanNode(build_config(), node_id="bad/id", target=FAKE_TARGET)
    with pytest.raises(InvalidRequestError):
        PlanNode(build_config(), timeout_default=50, timeout_max=10, target=FAKE_TARGET)


# --- the real planner ---------------------------------------------------------------------------
def test_real_planner_rejects_invalid_problems_before_the_queue(real_node):
    """The node validates the problem itself: invalid ones are answered at once, no worker runs."""
    cases = [({"goal": {"bogus": 1}}, "INVALID_PROBLEM"), ({"horizon": {"intervals": -3}}, "INVALID_PROBLEM"),
             ({"goal": {"ee_position": [50.0, 0.0]}}, "UNREACHABLE_GOAL")]
    done = real_node.node.pool.stats()["completed"]
    for ov, code in cases:
        replies, dt = ask_plan(real_node.session, "t-real", {"problem": "planar3-reach", "overrides": ov}, timeout=60)
        assert err_code(replies) == code, ov
        assert dt < PROMPT_S
    assert real_node.node.pool.stats()["completed"] == done


FLOOD_RATE_HZ = 60.0        # invalid requests per second (the probe sent 57/s)
FLOOD_PAD = 250_000         # [bytes] of padding in each invalid request
FLOOD_FACTOR = 2.0          # valid requests' median latency within this factor of the idle one ...
FLOOD_SLACK_S = 0.1         # [s] ... plus this (flood, node and client share one process on a 2-core machine)
N_VALID = 7


def test_a_flood_of_large_invalid_requests_keeps_valid_ones_fast(real_node):
    """250 KB requests with an invalid problem at 60/s: each is answered INVALID_PROBLEM by the
    node itself; valid requests meanwhile stay within 2x of their idle latency."""
    s = real_node.session
    valid = {"problem": "planar3-reach", "overrides": {"goal": {"ee_position": [0.3, 0.3]}}}
    ask_plan(s, "t-real", valid, timeout=120)                 # set-up outside the figures

    def median_latency() -> float:
        ts = []
        for _ in range(N_VALID):
            replies, dt = ask_plan(s, "t-real", valid, timeout=60)
            assert replies[0][0] == "ok"
            ts.append(dt)
        return sorted(ts)[N_VALID // 2]

    idle = median_latency()
    bad = json.dumps({"problem": "planar3-reach", "overrides": {"pad": "x" * FLOOD_PAD}}).encode()
    stop, codes, lock = threading.Event(), collections.Counter(), threading.Lock()

    def on_reply(r):
        code = "ok" if r.ok is not None else P.parse_error_payload(r.err.payload.to_bytes())["code"]
        with lock:
            codes[code] += 1

    def flood():
        with zenoh.open(client_config([real_node.port])) as fs:
            k, start = 0, time.monotonic()
            while not stop.wait(max(0.0, start + k / FLOOD_RATE_HZ - time.monotonic())):   # the flood's pace
                k += 1
                fs.get(P.node_plan_key("t-real"), zenoh.handlers.Callback(on_reply, lambda: None),
                       payload=bad, timeout=10)
    done = real_node.node.pool.stats()["completed"]
    th = threading.Thread(target=flood, daemon=True)
    t0 = time.monotonic()
    th.start()
    try:
        wait_until(lambda: sum(codes.values()) >= 10, 20, what="the flood to be answered")
        flooded = median_latency()
    finally:
        stop.set()
        th.join(10)
    rate = sum(codes.values()) / (time.monotonic() - t0)
    assert set(codes) == {"INVALID_PROBLEM"}, codes
    assert real_node.node.pool.stats()["completed"] == done + N_VALID     # no invalid one reached a worker
    assert flooded <= FLOOD_FACTOR * idle + FLOOD_SLACK_S, (idle, flooded)
    print(f"\nflood: {sum(codes.values())} invalid 250 KB requests answered at {rate:.0f}/s; valid plan median "
          f"{idle * 1e3:.0f} ms idle, {flooded * 1e3:.0f} ms under the flood")


def test_real_planner_timeout(real_node):
    """A solve that cannot finish in timeout_s: TIMEOUT (a failed plan or an error reply) in time."""
    timeout = 0.3
    replies, dt = ask_plan(real_node.session, "t-real", {
        "problem": "spatial7-reach", "timeout_s": timeout, "overrides": {"horizon": {"intervals": 150}}}, timeout=30)
    assert len(replies) == 1
    kind, data, _ = replies[0]
    code = P.parse_error_payload(data)["code"] if kind == "err" else (json.loads(data).get("error") or {}).get("code")
    assert code == "TIMEOUT", data[:300]
    assert dt <= timeout + DEADLINE_SLACK_S, dt
    replies, _ = ask_plan(real_node.session, "t-real", {"problem": "planar3-reach"}, timeout=120)
    assert replies[0][0] == "ok"


def test_every_shipped_problem_matches_the_in_process_plan(real_node, tmp_path):
    """Service and in-process plans of each shipped problem: same status, same end point, replayable.

    The service requests go one at a time from a thread while this process plans the same problems
    (two solvers on the two cores), so the file stays fast.
    """
    names = [n for n, _ in list_problems()]
    assert len(names) >= 8
    served: dict = {}

    def ask_all():
        with zenoh.open(client_config([real_node.port])) as s:
            for name in names:
                t0 = time.monotonic()
                served[name] = (ask_plan(s, "t-real", {"problem": name}, timeout=300)[0], time.monotonic() - t0)
    th = threading.Thread(target=ask_all, daemon=True)
    th.start()
    local = {}
    for name in names:
        t0 = time.monotonic()
        local[name] = (plan_in_process(name), time.monotonic() - t0)
    th.join(600)
    assert not th.is_alive()
    rows = []
    for name in names:
        replies, dt = served[name]
        assert len(replies) == 1 and replies[0][0] == "ok", (name, replies[0][1][:300])
        path = tmp_path / f"{name}.json"
        path.write_bytes(replies[0][1])
        sp = Plan.load(path)                              # from the JSON alone
        lp, ldt = local[name]
        rows.append(f"{name:18s} service {sp.status:6s} {dt:6.2f} s | in process {lp.status:6s} {ldt:6.2f} s"
                    + (f" | {(sp.error or lp.error or {}).get('code')}" if "failed" in (sp.status, lp.status) else ""))
        assert sp.problem == name
        assert sp.status == lp.status, (name, sp.error, lp.error)
        if lp.status == "solved":
            d = float(np.linalg.norm(np.asarray(sp.ee)[-1] - np.asarray(lp.ee)[-1]))
            assert d <= TOL_EE_M, (name, d)
            assert replay(sp).passed, name
        else:
            assert (sp.error or {}).get("code") == (lp.error or {}).get("code"), name
    print("\n" + "\n".join(rows))


# --- start-up: ports, configs, warm-up -----------------------------------------------------------
def test_port_in_use_is_address_in_use():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        t = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "ffplan", "serve", "--listen", f"tcp/127.0.0.1:{port}",
                            "--workers", "1", "--target", FAKE_TARGET], cwd=str(REPO), env=child_env(),
                           capture_output=True, text=True, timeout=120)
        dt = time.monotonic() - t
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "ffplan serve: error ADDRESS_IN_USE:" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert "field: --listen" in r.stderr and str(port) in r.stderr
    print(f"\nport in use: exit 2, ADDRESS_IN_USE in {dt:.2f} s")


def test_config_listen_map_is_honoured_as_written(tmp_path):
    """A per-mode listen map in --config: the node listens where the map says (no --listen)."""
    port = free_port()
    conf = tmp_path / "node.json5"
    conf.write_text('{ mode: "peer", listen: { endpoints: { peer: ["tcp/127.0.0.1:%d"], router: ["tcp/127.0.0.1:%d"] } },'
                    ' scouting: { multicast: { enabled: false } } }' % (port, free_port()))
    srv = ServeProcess(port, "--config", str(conf), "--workers", "1", "--target", FAKE_TARGET, node_id="t-map",
                       listen=False)
    try:
        srv.wait_ready()
        assert f"tcp/127.0.0.1:{port}" in "".join(srv.stdout)
        with zenoh.open(client_config([port])) as s:
            wait_until(lambda: [r for r in s.liveliness().get(P.node_token_key("t-map"), timeout=1)
                                if r.ok is not None], 10, what="the node on the map's endpoint")
            replies, _ = ask_plan(s, "t-map", {"problem": "planar3-reach", "timeout_s": 5})
            assert replies[0][0] == "ok"
    finally:
        srv.stop()


def test_warm_up_runs_before_the_token_and_health_says_ready():
    port = free_port()
    seen = []
    node = PlanNode(node_config(port), node_id="t-warm", workers=2, target=FAKE_TARGET,
                    warm=["planar3-reach", "planar2-pdw"])
    with zenoh.open(client_config([port])) as s:
        def on_token(sample):
            if sample.kind == zenoh.SampleKind.PUT:      # health as the node announces itself
                seen.append(json.loads(ask(s, P.node_health_key("t-warm"))[0][0][1]))
        sub = s.liveliness().declare_subscriber("ffplan/nodes/*", on_token)
        th = threading.Thread(target=node.start, kwargs={"ready_timeout_s": READY_S}, daemon=True)
        th.start()
        try:
            th.join(READY_S)
            wait_until(lambda: seen, 10, what="the token")
            h = seen[0]
            assert h["state"] == "ready" and h["warm"] == {"planar3-reach": "solved", "planar2-pdw": "solved"}
            assert node.pool.stats()["completed"] == 4                    # one plan per problem per worker
        finally:
            sub.undeclare()
            node.close(grace_s=0.0)
    assert node.health()["state"] == "draining"
    with pytest.raises(UnknownProblemError):
        PlanNode(node_config(free_port()), workers=1, target=FAKE_TARGET, warm=["no-such"]).start()


FIRST_CALL_TIMEOUT_S = 240.0   # [s] the request's timeout: generous, the suite shares 2 cores


def test_first_query_to_a_fresh_serve_with_an_empty_cache_is_solved(tmp_path, monkeypatch):
    """A newcomer's first plan: ``ffplan serve`` (no --warm) with an empty cache folder and the
    default ``FFPLAN_JIT`` (``auto``); the PIW analysis comes from the analyses shipped with
    ffplan (nothing computed, so nothing written to the cache), the NLP build is the call's
    set-up, outside the problem's 10 s budget, and its derivatives are compiled in the
    background (CasADi's VM meanwhile), so the first query is solved (not TIMEOUT) and
    replays from its JSON; the worker's background compiles then put the libraries on disk."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("FFPLAN_CACHE_DIR", str(cache))
    monkeypatch.delenv("FFPLAN_JIT", raising=False)
    port = free_port()
    srv = ServeProcess(port, "--workers", "1", node_id="t-first")
    try:
        srv.wait_ready()
        with zenoh.open(client_config([port])) as s:
            wait_until(lambda: [r for r in s.liveliness().get(P.node_token_key("t-first"), timeout=1)
                                if r.ok is not None], 10, what="the node's token")
            replies, dt = ask_plan(s, "t-first", {"problem": "planar3-reach", "timeout_s": FIRST_CALL_TIMEOUT_S},
                                   timeout=FIRST_CALL_TIMEOUT_S + 10)
        assert replies and replies[0][0] == "ok", replies[0][1][:300] if replies else "no reply"
        p = Plan.from_dict(json.loads(replies[0][1]))
        assert p.status == "solved" and replay(p).passed
        assert p.extra["setup_time_s"] > 0 and p.metrics["plan_time_s"] > p.extra["setup_time_s"]
        assert not list((cache / "piw").glob("*")), "the PIW analysis was computed, not read from the shipped data"
        deriv = p.extra["derivatives"]
        if compiler() is not None:
            assert deriv["eval"] == "vm" and len(deriv["compiling"]) == 4 * len(LEVELS), deriv
            wait_until(lambda: all(os.path.exists(lib) for lib in deriv["compiling"]), FIRST_CALL_TIMEOUT_S,
                       interval_s=0.5, what="the background compiles")
            wait_until(lambda: not list((cache / "jit").glob("*.casadi")), 60, what="the compile jobs' end")
        print(f"\nfirst query on an empty cache: {dt:.1f} s, set-up {p.extra['setup_time_s']:.1f} s, "
              f"derivatives {deriv['eval']}")
    finally:
        srv.stop()
