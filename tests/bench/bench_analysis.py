"""Benchmark of the analysis tools: in_piw query rate, analyze_workspace and VM throughput.

    python tests/bench/bench_analysis.py [--quick]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from ffplan.planner.model.robot import get_robot
from ffplan.planner.analysis.piw import analyze_workspace
from ffplan.planner.analysis.piw_cache import default_cache
from ffplan.planner.analysis.vm import VirtualManipulator


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    r = get_robot("planar2")
    n_grid = 40 if a.quick else 121
    default_cache().clear()
    t = time.perf_counter()
    piw = analyze_workspace(r, n_grid=n_grid, disk_cache=False)      # computed, not read from disk
    t_an = time.perf_counter() - t
    t = time.perf_counter()
    analyze_workspace(r, n_grid=n_grid, disk_cache=False)
    t_cached = time.perf_counter() - t
    rng = np.random.default_rng(0)
    P = rng.uniform(-2, 2, (20_000 if a.quick else 200_000, 2))
    t = time.perf_counter()
    for p in P:
        piw.in_piw(p)
    t_one = (time.perf_counter() - t) / len(P)
    t = time.perf_counter()
    piw.in_piw_many(P)
    t_many = (time.perf_counter() - t) / len(P)
    print(f"planar2 analyze_workspace(n_grid={n_grid}): {t_an:.2f} s, cached {t_cached * 1e6:.1f} us")
    print(f"in_piw: {t_one * 1e6:.2f} us/point; in_piw_many: {t_many * 1e9:.0f} ns/point")
    for name in ("planar3", "spatial6"):
        rr = get_robot(name)
        vm = VirtualManipulator.from_robot(rr)
        Q = rng.uniform(rr.lower, rr.upper, (100_000, rr.n))
        t = time.perf_counter()
        vm.radius(Q)
        print(f"{name} VM R(q): {(time.perf_counter() - t) / len(Q) * 1e9:.0f} ns/configuration")
        kw = dict(n_samples=400, n_refine=12) if a.quick else {}
        t = time.perf_counter()
        res = analyze_workspace(rr, **kw)
        print(f"{name} analyze_workspace{' (quick)' if a.quick else ''}: "
              f"{time.perf_counter() - t:.2f} s, PIW {res.piw_intervals}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
