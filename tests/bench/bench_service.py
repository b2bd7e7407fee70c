"""Service overhead and throughput (targets: Zenoh overhead <= 5 ms median; 2 workers >= 1.7x 1 worker).

    python tests/bench/bench_service.py [--quick] [--problem NAME] [--n N] [--m M] [--repeat R]
                                        [--target MODULE:FUNCTION] [--json]

1. **Latency** of a planned-before problem: ``ffplan.planner.planning.session.plan(problem)`` called in this process
   (after two warm-up calls: the NLP is built and the warm-start library has the problem), against
   the same request over Zenoh through :class:`ffplan.service.client.PlanClient` to an ``ffplan serve``
   child process with one worker (warmed the same way).  Medians of ``--n`` sequential calls.
   The service overhead of a request is its wall time over Zenoh minus the time it spent inside
   the worker (solve + plan JSON encoding, reported by the node in the reply attachment): request
   encoding, the loopback round trip, parsing, the queue, the worker pipe, decoding.  The
   difference of the two medians is printed too; on a shared machine it also carries the noise
   of the solve times of two different processes.
2. **Throughput**: ``--m`` requests of the planned-before problem (or, with ``--random-goals``, random
   reachable goals from :func:`ffplan.planner.batch.generate.random_cases`, seeded) submitted at once to a node with 1
   worker and to a node with 2 workers (queue large enough for all, every worker warmed on the problem
   first); plans per second = m / wall time from the first submit to the last answer.  Runs alternate 1, 2, 1, 2, ... with ``--repeat`` so a burst of outside
   load on the shared 2 cores does not land on one setting only; the 1-minute load average before each
   run is printed.  As a control, the same plans are made by plain processes without the service
   (1 process vs 2 processes with half each): what the shared machine gives two CPU-bound processes
   at that moment.

``--quick`` is a CI smoke run (few samples).  ``--target`` swaps the solve function (e.g.
``svc_fake_solver:fake_plan`` from ``tests/``) to measure the service without the planner.
"""
from __future__ import annotations

import argparse
import json
import logging
import multiprocessing as mp
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))

from ffplan.planner.batch.cases import Case  # noqa: E402  (after the tests folder is importable)
from ffplan.planner.batch.generate import random_cases  # noqa: E402
from ffplan.planner.pool import resolve_target  # noqa: E402
from ffplan.service.client import PlanClient  # noqa: E402
from zenoh_util import ServeProcess, client_config, free_port  # noqa: E402

TARGET_OVERHEAD_MS = 5.0
TARGET_SPEEDUP = 1.7
DEFAULT_TARGET = "ffplan.planner.planning.session:plan"


def _ms(xs):
    return 1e3 * statistics.median(xs)


def in_process_latency(target: str, problem: str, n: int, overrides=None) -> list[float]:
    fn = resolve_target(target)
    for _ in range(2):
        fn(problem, overrides)
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        p = fn(problem, overrides)
        out.append(time.perf_counter() - t0)
        assert getattr(p, "status", None) in ("solved", "failed")
    return out


def _node(workers: int, target: str, queue: int):
    srv = ServeProcess(free_port(), "--workers", str(workers), "--queue", str(queue), "--target", target)
    srv.wait_ready(180)
    return srv


def zenoh_latency(client, problem: str, n: int, overrides=None) -> tuple[list[float], list[float]]:
    """Wall times of ``client.plan`` and the time each request spent inside the worker."""
    for _ in range(2):
        client.plan(problem, overrides, timeout_s=120)
    wall, worker = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        r = client.plan(problem, overrides, timeout_s=120)
        wall.append(time.perf_counter() - t0)
        worker.append(float(r.server.get("worker_s") or 0.0))
    return wall, worker


def throughput_run(workers: int, target: str, problem: str, cases, warm_overrides) -> dict:
    m = len(cases)
    srv = _node(workers, target, queue=m + 4)
    try:
        # one node: no choice to make, so no health look-ups inside the timed submit loop
        with PlanClient(client_config([srv.port]), health_max_age_s=1e9, seed=0) as c:
            c.wait_for_nodes(1, timeout_s=20)
            for _ in range(2):    # every worker builds the NLP and has the problem in its library
                futures_wait([c.submit(problem, warm_overrides, timeout_s=120) for _ in range(workers)], timeout=300)
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            futs = [c.submit(cs.problem, cs.overrides or None, timeout_s=300) for cs in cases]
            done, not_done = futures_wait(futs, timeout=600)
            wall = time.perf_counter() - t0
            ok = sum(1 for f in done if f.exception() is None)
            solved = sum(1 for f in done if f.exception() is None and f.result().status == "solved")
    finally:
        srv.stop()
    return {"workers": workers, "requests": m, "answered": ok, "solved": solved, "lost": len(not_done),
            "wall_s": wall, "plans_per_s": ok / wall, "load_1min_before": load}


def _plan_many(target: str, cases) -> float:
    """In a fresh process: warm up on the first case, then plan all; returns the wall time [s]."""
    fn = resolve_target(target)
    for _ in range(2):
        fn(cases[0].problem, cases[0].overrides or None)
    t0 = time.perf_counter()
    for cs in cases:
        fn(cs.problem, cs.overrides or None)
    return time.perf_counter() - t0


def machine_baseline(target: str, cases) -> dict:
    """Plain processes, no service: 1 process planning all cases vs 2 processes planning half each.

    The ratio is what the machine gives two CPU-bound processes right now (other people's load
    included); the service's 1-vs-2-worker ratio is to be read against it.
    """
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=ctx) as ex:
        t1 = ex.submit(_plan_many, target, cases).result()
    half = len(cases) // 2
    with ProcessPoolExecutor(2, mp_context=ctx) as ex:
        t2 = max(f.result() for f in [ex.submit(_plan_many, target, cases[:half]),
                                      ex.submit(_plan_many, target, cases[half:])])
    return {"one_process_s": t1, "two_processes_s": t2, "speedup": t1 / t2}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI smoke: few samples, one repetition")
    ap.add_argument("--problem", default="planar3-reach")
    ap.add_argument("--n", type=int, default=None, help="latency samples (default 40, quick 8)")
    ap.add_argument("--m", type=int, default=None, help="throughput requests (default 80, quick 10)")
    ap.add_argument("--repeat", type=int, default=None, help="throughput runs per setting (default 3, quick 1)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--target", default=DEFAULT_TARGET, help=f"solve function (default {DEFAULT_TARGET})")
    ap.add_argument("--random-goals", action="store_true",
                    help="throughput with random reachable goals instead of the planned-before problem")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON too")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    n = a.n or (8 if a.quick else 40)
    m = a.m or (10 if a.quick else 80)
    reps = a.repeat or (1 if a.quick else 3)
    fake = a.target != DEFAULT_TARGET
    # the fake solver burns CPU like a solve; the real planner gets random reachable goals
    ov_latency = None        # the fake solver answers at once: latency = pure service overhead
    if fake:
        cases = [Case(problem=a.problem, overrides={"fake": {"spin_s": 0.05}}, id=f"c{i}") for i in range(m)]
    elif a.random_goals:
        cases = random_cases(a.problem, m, a.seed)
    else:
        cases = [Case(problem=a.problem, overrides={}, id=f"c{i}") for i in range(m)]

    print(f"bench_service: problem {a.problem}, target {a.target}, {os.cpu_count()} cores (shared), "
          f"load {os.getloadavg()[0]:.2f}", flush=True)
    # --- latency ----------------------------------------------------------------------------
    local = in_process_latency(a.target, a.problem, n, ov_latency)
    srv = _node(1, a.target, queue=4)
    try:
        with PlanClient(client_config([srv.port]), seed=0) as c:
            c.wait_for_nodes(1, timeout_s=20)
            remote, worker = zenoh_latency(c, a.problem, n, ov_latency)
    finally:
        srv.stop()
    overhead = _ms(remote) - _ms(local)
    per_request = [r - w for r, w in zip(remote, worker)]       # service cost around the solve itself
    service_ms = _ms(per_request)
    print(f"  latency ({n} calls): in process {_ms(local):.2f} ms median, over zenoh {_ms(remote):.2f} ms median; "
          f"difference of medians {overhead:.2f} ms", flush=True)
    print(f"  service overhead per request (zenoh wall - time inside the worker): median {service_ms:.2f} ms, "
          f"max {1e3 * max(per_request):.2f} ms (target <= {TARGET_OVERHEAD_MS:g} ms median: "
          f"{'met' if service_ms <= TARGET_OVERHEAD_MS else 'NOT met'}); worker median {_ms(worker):.2f} ms",
          flush=True)
    # --- throughput -------------------------------------------------------------------------
    runs = []
    for _ in range(reps):
        for w in (1, 2):
            r = throughput_run(w, a.target, a.problem, cases, ov_latency)
            runs.append(r)
            print(f"  workers {w}: {r['requests']} requests in {r['wall_s']:.2f} s = {r['plans_per_s']:.2f} plans/s "
                  f"({r['solved']} solved, {r['answered']} answered, {r['lost']} lost; load before "
                  f"{r['load_1min_before']:.2f})", flush=True)

    def med(w):
        return statistics.median(r["plans_per_s"] for r in runs if r["workers"] == w)
    t1, t2 = med(1), med(2)
    speedup = t2 / t1
    best = max(r["plans_per_s"] for r in runs if r["workers"] == 2) / \
        max(r["plans_per_s"] for r in runs if r["workers"] == 1)
    pairs = [runs[i + 1]["plans_per_s"] / runs[i]["plans_per_s"] for i in range(0, len(runs) - 1, 2)]
    print(f"  throughput: 1 worker {t1:.2f} plans/s, 2 workers {t2:.2f} plans/s (medians), speed-up {speedup:.2f}x "
          f"(target >= {TARGET_SPEEDUP}x: {'met' if speedup >= TARGET_SPEEDUP else 'NOT met'}); best vs best "
          f"{best:.2f}x; run pairs {', '.join(f'{x:.2f}x' for x in pairs)}", flush=True)
    base = machine_baseline(a.target, cases)
    print(f"  machine baseline without the service: 1 process {base['one_process_s']:.2f} s, 2 processes "
          f"{base['two_processes_s']:.2f} s for the same {m} plans = {base['speedup']:.2f}x "
          f"(load {os.getloadavg()[0]:.2f}); service / machine = {speedup / base['speedup']:.2f}", flush=True)
    res = {"problem": a.problem, "target": a.target, "n": n, "m": m, "repeat": reps,
           "latency_in_process_ms": _ms(local), "latency_zenoh_ms": _ms(remote),
           "difference_of_medians_ms": overhead, "service_overhead_ms": service_ms,
           "worker_ms": _ms(worker), "target_overhead_ms": TARGET_OVERHEAD_MS,
           "plans_per_s_1": t1, "plans_per_s_2": t2, "speedup": speedup, "speedup_best": best,
           "speedup_pairs": pairs, "target_speedup": TARGET_SPEEDUP,
           "machine_baseline": base, "runs": runs}
    if a.json:
        print(json.dumps(res, indent=1))
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
    sys.exit(0)
