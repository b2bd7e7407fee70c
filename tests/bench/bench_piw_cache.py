"""Benchmark of the planning PIW: computed, shipped, cached; and a newcomer's first plan.

    python tests/bench/bench_piw_cache.py [--quick]

For each robot and joint range (planning_piw(robot, problem_limits)): in a fresh process with
an empty cache folder the analysis read from the data shipped with ffplan (``problems/piw``;
"-" where none ships), then computed with the shipped data off (``FFPLAN_PIW_SHIPPED=0``, as
the first process of a machine paid it before), then in a fresh process with the cache the
computation wrote, then the in-process memo.  Uses temporary FFPLAN_CACHE_DIRs.

Then the whole first command of a newcomer, ``ffplan plan planar3-reach`` in a fresh process
with an empty cache folder, with and without the shipped analyses (wall time of the process:
imports, analysis, NLP build and its compile where FFPLAN_JIT compiles, seed, solve, replay).
``--first-plan-only PROBLEM``: only that command, for PROBLEM.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import ffplan.planner.analysis.piw as sg
from ffplan.planner.model.robot import get_robot
r = get_robot(sys.argv[1])
lim = sys.argv[2] == "limits"
t = time.perf_counter()
w = sg.planning_piw(r, lim)
t1 = time.perf_counter() - t
t = time.perf_counter()
sg.planning_piw(r, lim)
t2 = time.perf_counter() - t
from ffplan.planner.analysis.piw_cache import default_cache
print(json.dumps({"first": t1, "memo": t2, "import": t - t0 - t1 - t2, "piw": w.piw_intervals,
                  "pdw": w.pdw_intervals, "stats": default_cache().stats}))
"""


def _child(name, jr, env):
    p = subprocess.run([sys.executable, "-c", _CHILD, name, jr], env=env, capture_output=True,
                       text=True, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def _first_plan(shipped: bool, problem: str = "planar3-reach") -> tuple[float, str]:
    """Wall time [s] of ``ffplan plan PROBLEM`` in a fresh process, empty cache folder."""
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, FFPLAN_CACHE_DIR=d, FFPLAN_PIW_SHIPPED="1" if shipped else "0")
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "ffplan", "plan", problem, "-o",
                            os.path.join(d, "p.json")], env=env, capture_output=True, text=True)
        dt = time.perf_counter() - t0
    first = (p.stdout.strip().splitlines() or ["?"])[0]
    if p.returncode != 0:
        first = f"FAILED, exit {p.returncode}: {p.stderr.strip()[-200:]}"
    return dt, first


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="planar robots only")
    ap.add_argument("--first-plan-only", metavar="PROBLEM", default=None,
                    help="only the first plan of PROBLEM in a fresh process with an empty cache folder "
                         "(spatial7-reach: its NLP and re-solve structures built and compiled)")
    a = ap.parse_args(argv)
    if a.first_plan_only:
        dt, first = _first_plan(True, a.first_plan_only)
        print(f"load average {os.getloadavg()[0]:.2f} (2 cores); first plan of {a.first_plan_only}, fresh "
              f"process, empty cache folder: {dt:.2f} s  ({first})")
        return 0
    robots = ["planar2", "planar3"] + ([] if a.quick else ["spatial6", "spatial7"])
    print(f"load average {os.getloadavg()[0]:.2f} (2 cores)")
    print(f"{'robot':9s} {'range':7s} {'shipped [ms]':>12s} {'cold [s]':>9s} {'cached, new process [ms]':>25s} "
          f"{'memo [us]':>10s}  PIW [m]")
    for name in robots:
        for jr in ("limits", "full"):
            with tempfile.TemporaryDirectory() as d0, tempfile.TemporaryDirectory() as d:
                ship = _child(name, jr, dict(os.environ, FFPLAN_CACHE_DIR=d0))
                env = dict(os.environ, FFPLAN_CACHE_DIR=d, FFPLAN_PIW_SHIPPED="0")
                cold = _child(name, jr, env)
                warm = _child(name, jr, env)
            same = warm["piw"] == cold["piw"] and warm["pdw"] == cold["pdw"]
            shipped = (f"{ship['first'] * 1e3:12.1f}" if ship["stats"]["shipped"] else f"{'-':>12s}")
            if ship["stats"]["shipped"] and ship["piw"] != cold["piw"]:
                shipped += " (MISMATCH)"
            print(f"{name:9s} {jr:7s} {shipped} {cold['first']:9.2f} {warm['first'] * 1e3:25.1f} "
                  f"{warm['memo'] * 1e6:10.1f}  {[[round(x, 4) for x in iv] for iv in warm['piw']]}"
                  f"{'' if same else '  (MISMATCH)'}")
    for shipped in (True, False):
        dt, first = _first_plan(shipped)
        print(f"first plan, fresh process, empty cache folder, shipped analyses "
              f"{'on ' if shipped else 'off'}: {dt:.2f} s  ({first})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
