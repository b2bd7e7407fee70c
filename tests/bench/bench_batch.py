"""Batch throughput: the same seeded cases planned with 1 worker and with 2 (target: >= 1.7x).

    python tests/bench/bench_batch.py [--quick] [--n N] [--problem NAME] [--seed S] [--repeat R]

Each run is a fresh :func:`ffplan.planner.batch.runner.run_batch` into an empty folder (no resume) with the real
planner (``ffplan.planner.planning.session.plan``) in spawn-context worker processes.  Reported per run:

* end-to-end throughput = cases / wall time of the whole batch, worker start-up (imports, NLP
  builds) included — what a user waits for;
* steady throughput = cases answered after every worker had answered its first one, divided by the
  time between that moment and the last answer — the rate once the workers are warm.

The machine's 2 cores are shared with other people: the 1-minute load average before each run and
the CPU time the workers obtained (``getrusage(RUSAGE_CHILDREN)``: cores obtained = worker CPU
seconds / wall seconds; work per case = CPU seconds / case) are printed next to the figures, so a
speed-up below target can be told apart from a parallel overhead (same work per case, fewer cores
obtained = outside load), and runs alternate (1, 2, 1, 2, ...) when ``--repeat`` > 1 so a burst
of outside load does not land on one setting only.  ``--quick`` is a CI smoke run (few cases).
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

from ffplan.planner.batch.generate import random_cases
from ffplan.planner.batch.runner import BatchOptions, run_batch_results

TARGET_SPEEDUP = 1.7


def _steady(results, workers: int) -> float | None:
    """Cases per second after each worker's first answer (None when too few cases)."""
    done = sorted(r.finished_s for r in results if r.finished_s is not None)
    if len(done) <= workers + 1:
        return None
    t0, t1 = done[workers - 1], done[-1]
    return (len(done) - workers) / (t1 - t0) if t1 > t0 else None


def run_once(cases, workers: int, root: Path, solver: str) -> dict:
    out = Path(tempfile.mkdtemp(prefix=f"w{workers}-", dir=root))
    load = os.getloadavg()[0]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    summary, results = run_batch_results(cases, BatchOptions(out=out, workers=workers, resume=False,
                                                             progress=False, solver=solver))
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)      # the workers, joined at the end of the batch
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    return {"workers": workers, "wall_s": wall, "cases": len(cases), "solved": summary["counts"]["solved"],
            "failed": summary["counts"]["failed"], "end_to_end_cases_per_s": len(cases) / wall,
            "steady_cases_per_s": _steady(results, workers), "load_1min_before": load,
            "median_solve_time_s": summary["solve_time_s"]["median"], "worker_cpu_s": cpu,
            "cores_obtained": cpu / wall, "cases_per_cpu_s": len(cases) / cpu if cpu > 0 else None,
            "out": str(out)}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI smoke: few cases, one repetition")
    ap.add_argument("--n", type=int, default=None, help="number of cases (default 60, quick 8)")
    ap.add_argument("--problem", default="planar3-reach")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=None, help="repetitions per setting (default 2, quick 1)")
    ap.add_argument("--solver", default="ffplan.planner.planning.session:plan", help="module:function (default the real planner)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON too")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    n = a.n or (8 if a.quick else 60)
    reps = a.repeat or (1 if a.quick else 2)
    cases = random_cases(a.problem, n, a.seed)
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_batch-") as td:
        for _ in range(reps):
            for w in (1, 2):
                r = run_once(cases, w, Path(td), a.solver)
                runs.append(r)
                print(f"  workers {w}: {r['wall_s']:7.2f} s  {r['end_to_end_cases_per_s']:6.2f} cases/s end-to-end  "
                      f"{(r['steady_cases_per_s'] or float('nan')):6.2f} cases/s steady  "
                      f"solved {r['solved']}/{r['cases']}  cores obtained {r['cores_obtained']:.2f}  "
                      f"{r['cases_per_cpu_s']:.2f} cases/cpu-s  load before {r['load_1min_before']:.2f}", flush=True)

    def med(w, key):
        xs = [r[key] for r in runs if r["workers"] == w and r[key] is not None]
        return statistics.median(xs) if xs else None

    e1, e2 = med(1, "end_to_end_cases_per_s"), med(2, "end_to_end_cases_per_s")
    s1, s2 = med(1, "steady_cases_per_s"), med(2, "steady_cases_per_s")
    res = {"problem": a.problem, "cases": n, "seed": a.seed, "repeat": reps, "cpu_count": os.cpu_count(),
           "end_to_end_speedup": e2 / e1 if e1 and e2 else None,
           "steady_speedup": s2 / s1 if s1 and s2 else None, "target_speedup": TARGET_SPEEDUP, "runs": runs}
    print(f"bench_batch: {n} {a.problem} cases (seed {a.seed}), {reps} run(s) per setting, "
          f"{os.cpu_count()} cores (shared)")
    print(f"  1 worker : {e1:.2f} cases/s end-to-end, " + (f"{s1:.2f} steady" if s1 else "steady n/a"))
    print(f"  2 workers: {e2:.2f} cases/s end-to-end, " + (f"{s2:.2f} steady" if s2 else "steady n/a"))
    c1, c2 = med(1, "cores_obtained"), med(2, "cores_obtained")
    k1, k2 = med(1, "cases_per_cpu_s"), med(2, "cases_per_cpu_s")
    res.update(cores_obtained={"1": c1, "2": c2}, cases_per_cpu_s={"1": k1, "2": k2})
    print(f"  CPU the workers got: {c1:.2f} cores (1 worker), {c2:.2f} cores (2 workers); work per case "
          f"{1 / k1:.3f} vs {1 / k2:.3f} cpu-s; cores ratio x work ratio = {c2 / c1:.2f} x {k2 / k1:.2f} = "
          f"{c2 / c1 * k2 / k1:.2f}x (what the wall speed-up follows)")
    sp = res["end_to_end_speedup"]
    ss = res["steady_speedup"]
    print(f"  speed-up 2 vs 1: end-to-end {sp:.2f}x, steady " + (f"{ss:.2f}x" if ss else "n/a")
          + f"  (target >= {TARGET_SPEEDUP}x: {'met' if sp and sp >= TARGET_SPEEDUP else 'NOT met'} end-to-end)")
    if a.json:
        print(json.dumps(res, indent=1))
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
    sys.exit(0)
