"""Benchmark of the planning PIW: cold analysis vs the on-disk cache in a fresh process.

    python tests/bench/bench_piw_cache.py [--quick]

For each robot and joint range (planning_piw(robot, problem_limits)): the analysis computed
(disk cache off, as the first process of a machine pays it), then in a fresh process with the
cache written by the first, then the in-process memo.  Uses a temporary FFPLAN_CACHE_DIR.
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
print(json.dumps({"first": t1, "memo": t2, "import": t - t0 - t1 - t2, "piw": w.piw_intervals,
                  "pdw": w.pdw_intervals}))
"""


def _child(name, jr, env):
    p = subprocess.run([sys.executable, "-c", _CHILD, name, jr], env=env, capture_output=True,
                       text=True, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="planar robots only")
    a = ap.parse_args(argv)
    robots = ["planar2", "planar3"] + ([] if a.quick else ["spatial6", "spatial7"])
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, FFPLAN_CACHE_DIR=d)
        print(f"{'robot':9s} {'range':7s} {'cold [s]':>9s} {'cached, new process [ms]':>25s} "
              f"{'memo [us]':>10s}  PIW [m]")
        for name in robots:
            for jr in ("limits", "full"):
                cold = _child(name, jr, env)
                warm = _child(name, jr, env)
                same = warm["piw"] == cold["piw"] and warm["pdw"] == cold["pdw"]
                print(f"{name:9s} {jr:7s} {cold['first']:9.2f} {warm['first'] * 1e3:25.1f} "
                      f"{warm['memo'] * 1e6:10.1f}  {[[round(x, 4) for x in iv] for iv in warm['piw']]}"
                      f"{'' if same else '  (MISMATCH)'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
