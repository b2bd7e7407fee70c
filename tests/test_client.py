"""ffplan.service.client and ``ffplan query``: discovery, least-loaded choice, fail-over, load, auth.

Nodes are real ``ffplan serve`` child processes on 127.0.0.1 (own process
groups, always killed by the fixtures).  The scripted solve function
(``tests/svc_fake_solver.py``) makes solves last long enough to kill a node
mid-request; the load test and the ``ffplan query`` vs ``ffplan plan`` test run the real planner.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import wait as futures_wait

import numpy as np
import pytest
import zenoh

from ffplan.planner import errors
from ffplan.planner.results.plan import Plan
from ffplan.service import protocol as P
from ffplan.service.client import PlanClient, ServiceReply
from zenoh_util import (FAKE_TARGET, REPO, ServeProcess, child_env, client_config, endpoint, free_port,
                        node_config, rss_tree_kb, serve_pair, wait_until)

RSS_TOL = 0.10             # memory after the load run within 10 % of before
N_LOAD = 100               # concurrent requests in the load test
LOAD_DEADLINE_S = 240.0    # [s] every one of them answered by then
CLI_TIMEOUT_S = 60.0


@pytest.fixture
def servers():
    started = []

    def start(*args, node_id=None, port=None):
        s = ServeProcess(port or free_port(), *args, node_id=node_id)
        started.append(s)
        return s
    yield start
    for s in started:
        s.stop()


@pytest.fixture(scope="module")
def pair():
    """Nodes c-a and c-b (fake solver, 2 workers each); c-b joins the network through c-a."""
    args = ("--workers", "2", "--queue", "8", "--target", FAKE_TARGET)
    with serve_pair(("c-a", *args), ("c-b", *args)) as nodes:
        yield nodes


def run_cli(*args, timeout=CLI_TIMEOUT_S):
    return subprocess.run([sys.executable, "-m", "ffplan", *args], cwd=str(REPO), env=child_env(),
                          capture_output=True, text=True, timeout=timeout)


# --- discovery and choice -----------------------------------------------------------------------
def test_discovers_both_nodes_through_one_endpoint(pair):
    a, b = pair
    with PlanClient(client_config([a.port]), seed=1) as c:
        assert c.wait_for_nodes(2, timeout_s=15) == ["c-a", "c-b"]
        h = c.health()
        assert set(h) == {"c-a", "c-b"} and all(v["workers"] == 2 for v in h.values())
        r = c.plan("planar3-reach", node="c-b", timeout_s=10)       # routed through c-a
        assert isinstance(r, ServiceReply) and r.node == "c-b" and r.status == "solved"
        assert [p["name"] for p in c.problems()][:1] == ["planar2-pdw"]


def test_least_loaded_and_p2c_avoid_the_busy_node(pair):
    a, b = pair
    for strategy in ("least-loaded", "p2c"):
        with PlanClient(client_config([a.port, b.port]), strategy=strategy, seed=2, health_max_age_s=0.0) as c:
            c.wait_for_nodes(2, timeout_s=15)
            blockers = [c.submit("planar3-reach", {"fake": {"sleep_s": 1.5}}, node="c-a", timeout_s=10)
                        for _ in range(2)]
            wait_until(lambda: c.health().get("c-a", {}).get("busy") == 2, 5, what="c-a to be busy")
            picks = [c.plan("planar3-reach", timeout_s=10).node for _ in range(3)]
            assert picks == ["c-b"] * 3, (strategy, picks)
            assert all(f.result(15).node == "c-a" for f in blockers)


def test_unknown_problem_and_typed_errors_come_back_typed(pair):
    a, _ = pair
    with PlanClient(client_config([a.port]), seed=3) as c:
        c.wait_for_nodes(2, timeout_s=15)
        with pytest.raises(errors.UnknownProblemError):
            c.plan("no-such-problem", timeout_s=5)
        with pytest.raises(errors.InfeasibleError):
            c.plan("planar3-reach", {"fake": {"raise": "INFEASIBLE"}}, timeout_s=5)
        t = time.monotonic()
        with pytest.raises(errors.PlanTimeoutError):
            c.plan("planar3-reach", {"fake": {"hang": True}}, timeout_s=0.5)
        assert time.monotonic() - t < 0.5 + 1.0
        with pytest.raises(errors.InvalidRequestError):
            c.plan("planar3-reach", {"x": float("nan")})


def test_stale_and_foreign_replies_are_discarded(pair):
    a, _ = pair
    with PlanClient(client_config([a.port]), seed=4) as c:
        c.wait_for_nodes(1, timeout_s=15)
        r = c.plan("planar3-reach", request_id="once-1", timeout_s=5)
        before = c.stats["discarded"]
        # a late duplicate of the same answer for a finished request: dropped, the result stands
        c._events.put(("reply", "once-1", 1, True, json.dumps(r.plan).encode(), b'{"id": "once-1"}'))
        wait_until(lambda: c.stats["discarded"] == before + 1, 5, what="the duplicate to be discarded")
        assert c.stats["answered"] == 1
        # a reply carrying another request's id is not taken for this one
        fut = c.submit("planar3-reach", {"fake": {"sleep_s": 0.5}}, request_id="once-2", timeout_s=5)
        wait_until(lambda: c.in_flight().get("once-2"), 5, what="dispatch")
        att = 1
        c._events.put(("reply", "once-2", att, True, json.dumps(r.plan).encode(), b'{"id": "someone-else"}'))
        res = fut.result(10)
        assert res.request_id == "once-2" and c.stats["discarded"] == before + 2
        assert c.stats["answered"] == 2


def test_no_node_is_unavailable_fast():
    port = free_port()                       # nobody listens here
    with PlanClient(client_config([port]), discovery_timeout_s=1.0) as c:
        t = time.monotonic()
        with pytest.raises(errors.ServiceUnavailableError):
            c.plan("planar3-reach", timeout_s=5)
        assert time.monotonic() - t < 3.0


# --- fail-over ----------------------------------------------------------------------------------
@pytest.mark.parametrize("endpoints", ["both", "killed-only"])
def test_failover_when_a_node_is_killed_mid_request(servers, endpoints):
    """SIGKILL of the node holding requests: each is answered once, by the other node.

    ``killed-only``: the client knows only the endpoint of the node that dies; it reached
    f-b through Zenoh's peer gossip and keeps that link.
    """
    a = servers("--workers", "2", "--queue", "8", "--target", FAKE_TARGET, node_id="f-a")
    a.wait_ready()
    b = servers("--workers", "2", "--queue", "8", "--target", FAKE_TARGET, "--connect", endpoint(a.port),
                node_id="f-b")
    b.wait_ready()
    n = 6
    ports = [a.port, b.port] if endpoints == "both" else [a.port]
    with PlanClient(client_config(ports), seed=5, health_max_age_s=0.0) as c:
        assert c.wait_for_nodes(2, timeout_s=15) == ["f-a", "f-b"]
        futs = [c.submit("planar3-reach", {"fake": {"sleep_s": 1.0}}, request_id=f"fo-{i}", timeout_s=20)
                for i in range(n)]
        wait_until(lambda: c.health().get("f-a", {}).get("busy", 0) >= 1, 5, what="f-a to be solving")
        on_a = [rid for rid, node in c.in_flight().items() if node == "f-a"]
        assert on_a, "no request went to f-a"
        a.kill_group()                                  # SIGKILL the node and its workers mid-solve
        done, not_done = futures_wait(futs, timeout=30)
        assert not not_done, "requests lost"
        replies = [f.result() for f in futs]            # no exception: every request got a plan
        assert sorted(r.request_id for r in replies) == sorted(f"fo-{i}" for i in range(n))
        assert all(r.status == "solved" and r.node == "f-b" for r in replies if r.request_id in on_a)
        for r in replies:
            if r.request_id in on_a:
                assert r.attempts[0]["node"] == "f-a" and r.attempts[0]["outcome"] in ("node lost", "no reply")
                assert r.attempts[-1] == {"node": "f-b", "outcome": "plan"}
        assert c.stats["answered"] == n and c.stats["errors"] == 0 and c.stats["failovers"] >= len(on_a)
        wait_until(lambda: c.nodes() == ["f-b"], 5, what="f-a's token to vanish")
        hb = c.health()["f-b"]
        # f-b solved its own share plus each failed-over request, each exactly once
        assert hb["served"] == sum(1 for r in replies if r.node == "f-b") == n
        print(f"\nfail-over: {len(on_a)} of {n} requests were on the killed node; all {n} answered by f-b "
              f"(failovers {c.stats['failovers']}, discarded {c.stats['discarded']})")


# --- load ---------------------------------------------------------------------------------------
def test_load_100_concurrent_against_2_workers(servers):
    srv = servers("--workers", "2", "--queue", "8", node_id="l-1")
    srv.wait_ready()
    with PlanClient(client_config([srv.port]), seed=6, health_max_age_s=0.0) as c:
        c.wait_for_nodes(1, timeout_s=15)

        def burst():
            t0 = time.monotonic()
            futs = [c.submit("planar3-reach", timeout_s=120) for _ in range(N_LOAD)]
            done, not_done = futures_wait(futs, timeout=LOAD_DEADLINE_S)
            assert not not_done, f"{len(not_done)} requests hang"
            plans = busy = 0
            for f in futs:
                exc = f.exception()
                if exc is None:
                    assert f.result().plan["schema"] == "ffplan/plan@1"
                    plans += 1
                else:
                    assert isinstance(exc, errors.BusyError), repr(exc)
                    busy += 1
            return plans, busy, time.monotonic() - t0

        warm = burst()                                  # warm-up: NLP caches, zenoh buffers
        rss0 = rss_tree_kb(srv.pid)
        plans, busy, dt = burst()
        rss1 = rss_tree_kb(srv.pid)
        assert plans + busy == N_LOAD and plans >= 10     # 2 running + 8 queued at least
        h = c.health()["l-1"]
        assert h["busy"] == 0 and h["queue"] == 0 and h["restarts"] == 0
        print(f"\nload (the real planner): {N_LOAD} concurrent -> {plans} plans, "
              f"{busy} BUSY in {dt:.2f} s (warm-up {warm[0]} plans / {warm[1]} BUSY); "
              f"RSS server+workers {rss0 / 1024:.1f} MB before, {rss1 / 1024:.1f} MB after "
              f"({100 * (rss1 - rss0) / rss0:+.1f} %)")
        assert abs(rss1 - rss0) <= RSS_TOL * rss0


# --- authentication -----------------------------------------------------------------------------
def test_user_password_config_keeps_out_clients_without_credentials(servers, tmp_path):
    creds = tmp_path / "credentials.txt"
    creds.write_text("alice:s3cret-alice\nnode:s3cret-node\n")
    port = free_port()
    conf = tmp_path / "node.json5"
    conf.write_text(json.dumps({
        "mode": "peer",
        "listen": {"endpoints": [endpoint(port)]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": "node", "password": "s3cret-node",
                                          "dictionary_file": str(creds)}}},
    }, indent=1))
    srv = servers("--config", str(conf), "--workers", "1", "--target", FAKE_TARGET, node_id="auth-1", port=port)
    # ServeProcess adds --listen for the same endpoint; the config's endpoint is identical
    srv.wait_ready()
    good = {"user": "alice", "password": "s3cret-alice"}
    with PlanClient(client_config([port], auth=good), seed=7) as c:
        assert c.wait_for_nodes(1, timeout_s=15) == ["auth-1"]
        assert c.plan("planar3-reach", timeout_s=10).status == "solved"
    for auth in (None, {"user": "alice", "password": "wrong"}, {"user": "mallory", "password": "s3cret-alice"}):
        with PlanClient(client_config([port], auth=auth), discovery_timeout_s=1.5) as c:
            with pytest.raises(errors.ServiceUnavailableError):
                c.plan("planar3-reach", timeout_s=5)
            assert c.nodes() == []
            replies = list(c.session.get(P.KEY_PLAN, payload=b'{"problem": "planar3-reach"}', timeout=1.5))
            assert replies == []


# --- ffplan query -------------------------------------------------------------------------------
def test_ffplan_query_cli(pair, tmp_path):
    a, _ = pair
    out = tmp_path / "plan.json"
    r = run_cli("query", "planar3-reach", "--connect", endpoint(a.port), "-o", str(out), "--timeout", "10")
    assert r.returncode == 0, r.stderr
    assert "planar3-reach: SOLVED" in r.stdout and "served by node c-" in r.stdout
    assert Plan.load(out).problem == "planar3-reach"
    r = run_cli("query", "planar3-reach", "--connect", endpoint(a.port), "--json", "--set", "fake.sleep_s=0.01")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["extra"]["overrides"] == {"fake": {"sleep_s": 0.01}}
    for args, code in ((["no-such-problem"], "UNKNOWN_PROBLEM"),
                       (["planar3-reach", "--set", "fake.raise='INFEASIBLE'"], "INFEASIBLE"),
                       (["planar3-reach", "--set", "fake.hang=true", "--timeout", "0.5"], "TIMEOUT")):
        r = run_cli("query", *args, "--connect", endpoint(a.port))
        assert r.returncode == 2 and f"error {code}" in r.stderr, (args, r.returncode, r.stderr)
    r = run_cli("query", "planar3-reach", "--connect", endpoint(free_port()), "--discovery-timeout", "1")
    assert r.returncode == 2 and "UNAVAILABLE" in r.stderr, r.stderr


def test_ffplan_query_writes_the_plan_ffplan_plan_writes(servers, tmp_path):
    srv = servers("--workers", "1", node_id="q-real")
    srv.wait_ready()
    q, p = tmp_path / "query.json", tmp_path / "plan.json"
    rq = run_cli("query", "planar3-reach", "--connect", endpoint(srv.port), "-o", str(q), timeout=180)
    rv = run_cli("query", "planar3-reach", "--connect", endpoint(srv.port), "--verify", timeout=180)
    assert rv.returncode == 0 and "verified on this machine" in rv.stdout, rv.stderr   # a real plan passes
    rp = run_cli("plan", "planar3-reach", "-o", str(p), timeout=180)
    assert rq.returncode == rp.returncode == 0, (rq.stderr, rp.stderr)
    # the same summary lines (plus where it was served)
    first = lambda out: out.splitlines()[0]
    assert first(rq.stdout) == first(rp.stdout)
    assert "served by node q-real" in rq.stdout
    a, b = Plan.load(q), Plan.load(p)
    assert a.status == b.status == "solved" and a.joint_names == b.joint_names
    assert np.asarray(a.q).shape == np.asarray(b.q).shape
    assert float(np.linalg.norm(np.asarray(a.ee)[-1] - np.asarray(b.ee)[-1])) <= 1e-4


# --- stalls, strangers and malformed peers ---------------------------------------------------
STALL_SLACK_S = 1.5        # [s] fail-over after a stall within stall_after_s + stall_timeout_s plus this
SILENT_SLACK_S = 0.25      # [s] a plan with a silent queryable around: within this of the idle latency
N_LATENCY = 5              # plans per latency figure


class Rogue:
    """A peer session that joins the service: a liveliness token, a health answer, a plan behaviour.

    Args:
        port: the endpoint of a node to connect to (the rogue listens too, so clients link to it).
        node: announce ``ffplan/nodes/<node>`` (None: no token).
        health: the health JSON it answers on ``ffplan/nodes/<node>/health`` (None: no health).
        plan: ``"mute"`` to take plan queries on its node key and never answer them.
        wildcard: a silent queryable on ``ffplan/**`` that holds every query it gets.
    """

    def __init__(self, port, node=None, health=None, plan=None, wildcard=False):
        self.session = zenoh.open(node_config(free_port(), connect=[endpoint(port)]))
        self.held, self.seen, self.ents = [], [], []
        s = self.session
        if wildcard:
            self.ents.append(s.declare_queryable("ffplan/**", self._hold))
        if node is not None and health is not None:
            body = json.dumps(health).encode()

            def answer(q):
                self.seen.append(str(q.key_expr))
                q.reply(P.node_health_key(node), body)
                q.drop()
            self.ents.append(s.declare_queryable(P.node_health_key(node), answer, complete=True))
        if node is not None and plan == "mute":
            self.ents.append(s.declare_queryable(P.node_plan_key(node), self._hold, complete=True))
        if node is not None:
            self.ents.append(s.liveliness().declare_token(P.node_token_key(node)))

    def _hold(self, q):
        self.seen.append(str(q.key_expr))
        self.held.append(q)

    def close(self):
        for e in self.ents[::-1]:
            e.undeclare()
        self.held.clear()
        self.session.close()


def test_failover_when_a_node_stalls_sigstop(servers):
    """SIGSTOP of the node holding requests: its health probe times out and they fail over."""
    a = servers("--workers", "2", "--queue", "8", "--target", FAKE_TARGET, node_id="s-a")
    a.wait_ready()
    b = servers("--workers", "2", "--queue", "8", "--target", FAKE_TARGET, "--connect", endpoint(a.port),
                node_id="s-b")
    b.wait_ready()
    with PlanClient(client_config([a.port, b.port]), seed=8, health_max_age_s=0.0) as c:
        assert c.wait_for_nodes(2, timeout_s=15) == ["s-a", "s-b"]
        futs = [c.submit("planar3-reach", {"fake": {"sleep_s": 1.0}}, request_id=f"st-{i}", timeout_s=20)
                for i in range(4)]
        on_a = wait_until(lambda: [r for r, n in c.in_flight().items() if n == "s-a"], 5, what="a request on s-a")
        os.killpg(a.pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        try:
            wait_until(lambda: c.stats["stalls"] >= 1, 20, what="the stall to be noticed")
            t_detect = time.monotonic() - t_stop
            replies = [f.result(30) for f in futs]
            t = time.monotonic()
            after = c.plan("planar3-reach", timeout_s=20)       # s-a is avoided now, without waiting for it
            t_after = time.monotonic() - t
        finally:
            os.killpg(a.pid, signal.SIGCONT)
        assert all(r.status == "solved" for r in replies)
        for r in replies:
            if r.request_id in on_a:
                assert r.attempts[0] == {"node": "s-a", "outcome": "stalled"} and r.node == "s-b", r.attempts
        assert t_detect <= c.stall_after_s + c.stall_timeout_s + STALL_SLACK_S
        assert after.node == "s-b" and t_after < 1.0 + HEALTH_WAIT_SLACK_S
        print(f"\nstall: {len(on_a)} of 4 requests on the SIGSTOPped node; fail-over {t_detect:.2f} s after "
              f"SIGSTOP (Zenoh's query timeout would be {20 + c.reply_slack_s:g} s, the lease 10 s); "
              f"next plan {t_after:.3f} s")


HEALTH_WAIT_SLACK_S = 0.6    # [s] a submit may wait this long for health figures


def test_a_node_that_never_answers_is_failed_over_on_zenohs_timeout(pair):
    a, _ = pair
    mute = Rogue(a.port, node="r-mute", health={"workers": 100, "busy": 0, "queue": 0}, plan="mute")
    try:
        with PlanClient(client_config([a.port]), seed=9, health_max_age_s=0.0, reply_slack_s=0.5) as c:
            wait_until(lambda: "r-mute" in c.nodes(), 15, what="the mute node to be seen")
            futs = [c.submit("planar3-reach", timeout_s=1.0, request_id=f"mute-{i}") for i in range(4)]
            replies = [f.result(20) for f in futs]
        hit = [r for r in replies if r.attempts[0]["node"] == "r-mute"]
        assert hit, [r.attempts for r in replies]
        assert all(r.node in ("c-a", "c-b") and r.status == "solved" for r in replies)
        assert all(r.attempts[0]["outcome"] == "timeout" for r in hit)
        assert c.stats["ignored"] >= len(hit)          # Zenoh's "Timeout" error reply is not an answer
        assert any(b'"mute-' in bytes(q.payload.to_bytes()) for q in mute.held)
    finally:
        mute.close()


def test_malformed_health_is_ignored_and_logged_once(pair, caplog):
    a, _ = pair
    bad = Rogue(a.port, node="r-bad", health={"workers": "many", "busy": "x"})
    try:
        with PlanClient(client_config([a.port]), seed=10, health_max_age_s=0.0) as c:
            wait_until(lambda: "r-bad" in c.nodes(), 15, what="the bad node to be seen")
            with caplog.at_level("WARNING", logger="ffplan.service.nodes"):
                replies = [c.plan("planar3-reach", timeout_s=5) for _ in range(3)]
            assert all(r.status == "solved" and r.node in ("c-a", "c-b") for r in replies)
            assert "r-bad" in c.health()
        warned = [r for r in caplog.records if "r-bad" in r.getMessage()]
        assert len(warned) == 1 and "malformed health" in warned[0].getMessage()
        assert len(bad.seen) >= 3                        # it was asked every time, and ignored every time
    finally:
        bad.close()


def test_a_silent_queryable_on_ffplan_delays_nothing_and_sees_no_request(pair):
    a, _ = pair

    def latencies(c):
        out = []
        for i in range(N_LATENCY):
            t = time.monotonic()
            assert c.plan("planar3-reach", timeout_s=5).status == "solved"
            out.append(time.monotonic() - t)
        return sorted(out)[N_LATENCY // 2]

    with PlanClient(client_config([a.port]), seed=11, health_max_age_s=0.0) as c:
        c.wait_for_nodes(2, timeout_s=15)
        idle = latencies(c)
        silent = Rogue(a.port, wildcard=True)
        try:
            wait_until(lambda: (c.health(timeout_s=0.2), silent.seen)[1], 15, what="the silent queryable to be reached")
            with_silent = latencies(c)
            t = time.monotonic()
            assert c.problems()
            t_problems = time.monotonic() - t
        finally:
            plan_keys = [k for k in silent.seen if k.endswith("/plan")]
            silent.close()
    assert with_silent <= idle + SILENT_SLACK_S and t_problems < SILENT_SLACK_S
    assert plan_keys == [], plan_keys
    print(f"\nsilent queryable on ffplan/**: median plan {idle * 1e3:.0f} ms idle, {with_silent * 1e3:.0f} ms "
          f"with it; problems() {t_problems * 1e3:.0f} ms; it saw {len(silent.seen)} queries, none a plan request")


# --- trust: client-side verification -----------------------------------------------------------
VERIFY_TIMEOUT_S = 60.0    # [s] real planar3-reach plans on the honest and the forging node (a cold worker's set-up)


@pytest.fixture(scope="module")
def honest_and_forger():
    """v-h serves replayable plans, v-f forged ones (tests/svc_fake_solver.py), one worker each."""
    with serve_pair(("v-h", "--workers", "1", "--target", "svc_fake_solver:answering_plan"),
                    ("v-f", "--workers", "1", "--target", "svc_fake_solver:forged_plan")) as nodes:
        yield nodes


def test_verify_rejects_forged_plans_and_fails_over(honest_and_forger):
    h, f = honest_and_forger
    with PlanClient(client_config([h.port, f.port]), seed=12, verify=True, health_max_age_s=0.0) as c:
        assert c.wait_for_nodes(2, timeout_s=15) == ["v-f", "v-h"]
        futs = [c.submit("planar3-reach", timeout_s=VERIFY_TIMEOUT_S, request_id=f"vf-{i}") for i in range(4)]
        replies = [fu.result(4 * VERIFY_TIMEOUT_S) for fu in futs]
        assert all(r.node == "v-h" and r.status == "solved" for r in replies)
        forged = [r for r in replies if r.attempts[0]["node"] == "v-f"]
        assert forged and all(r.attempts[0]["outcome"] == "VERIFICATION_FAILED" for r in forged)
        assert c.stats["rejected"] == len(forged) and c.stats["verified"] == 4
        with pytest.raises(errors.PlanVerificationError) as ei:
            c.plan("planar3-reach", timeout_s=VERIFY_TIMEOUT_S, node="v-f")
        assert ei.value.code == "VERIFICATION_FAILED" and "replay" in str(ei.value)
    with PlanClient(client_config([f.port]), seed=13) as c:      # without verify the forgery passes
        c.wait_for_nodes(2, timeout_s=15)
        assert c.plan("planar3-reach", timeout_s=VERIFY_TIMEOUT_S, node="v-f").plan["extra"]["fake"] == "forged"


def test_ffplan_query_verify(honest_and_forger):
    h, f = honest_and_forger
    r = run_cli("query", "planar3-reach", "--connect", endpoint(h.port), "--verify", "--node", "v-f")
    assert r.returncode == 2 and "error VERIFICATION_FAILED" in r.stderr, (r.returncode, r.stderr)
    r = run_cli("query", "planar3-reach", "--connect", endpoint(h.port), "--verify", "--node", "v-h")
    assert r.returncode == 0 and "verified on this machine" in r.stdout, r.stderr
