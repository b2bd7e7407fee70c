"""Benchmark: seeded disc or capsule placements on planar3-obstacle's arm sweep (tests/obstacle_util.py).

Prints, per placement, the status, the solve and plan times, Ipopt iterations, the seed's
status and the dense check (tests/../dense_check) of the plan between its knots; then the
distribution: the solved rate, the worst clearance between samples over solved plans, and
the median / quartiles of the plan times.  Run: ``python tests/bench/bench_obstacle_sweep.py
[--count N] [--seed S] [--kind sphere|capsule] [--default-seeds] [--quick]`` (defaults 20 discs, seed 1, starting
from the link-obstacle seed :mod:`ffplan.planner.planning.obstacle_seed`; ``--default-seeds``: the
pipeline's own seeds; ``--quick``: 1 placement, the suite's smoke run).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from obstacle_util import placements, reference_plan, solve_placement  # noqa: E402

from ffplan.planner.results.dense_check import dense_check  # noqa: E402


def main(count: int = 20, seed: int = 1, link_seed: int = 1, kind: str = "sphere") -> None:
    ref = reference_plan()
    rows = []
    for i, ob in enumerate(placements(ref, count, seed, kind=kind)):
        t0 = time.perf_counter()
        problem, p = solve_placement(ob, link_seed=bool(link_seed))
        wall = time.perf_counter() - t0
        rep = dense_check(p, problem) if len(p.t) > 1 else None
        seed = p.extra.get("seed") or {}
        seed_status = f"{p.metrics.get('guess')}/{seed.get('planner')}"
        rows.append((p.solved, wall, p.metrics.get("solve_time_s"), rep))
        print(f"{i:2d} c=({ob['center'][0]:+.3f},{ob['center'][1]:+.3f}) r={ob['radius']:.3f}{' axis=' + str(np.round(ob['half_axis'], 3)) if 'half_axis' in ob else ''} "
              f"{p.status:6s} wall {wall:6.1f} s  solve {p.metrics.get('solve_time_s') or 0:6.2f} s "
              f"iters {p.metrics.get('ipopt_iterations')}  guess {seed_status}  "
              + ("" if rep is None else f"dense min {rep.min_clearance_m:+.4f} m bound "
                 f"{rep.clearance_bound_m:+.4f} m passed {rep.passed}")
              + ("" if p.solved else f"  [{(p.error or {}).get('code')}]"), flush=True)
    solved = [r for r in rows if r[0]]
    walls = np.array([r[1] for r in rows])
    print(f"solved {len(solved)}/{len(rows)} ({100 * len(solved) / len(rows):.0f} %)")
    if solved:
        print("worst dense clearance over solved plans: "
              f"{min(r[3].min_clearance_m for r in solved):.4f} m (bound "
              f"{min(r[3].clearance_bound_m for r in solved):.4f} m); solved plans entering an "
              f"obstacle: {sum(r[3].min_clearance_m < 0 for r in solved)}")
    q = np.percentile(walls, [25, 50, 75])
    print(f"plan wall time [s]: median {q[1]:.1f}, quartiles {q[0]:.1f} .. {q[2]:.1f}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--kind", choices=("sphere", "capsule"), default="sphere")
    ap.add_argument("--default-seeds", action="store_true")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    main(1 if a.quick else a.count, a.seed, 0 if a.default_seeds else 1, a.kind)
