"""Benchmark: evaluating J* and Z for spatial7 — CasADi twin vs pinocchio's numeric path.

Prints the median time per evaluation of each path and their ratio (one run,
same machine, interleaved so that noise hits both).  ``--quick`` for a CI smoke.

    python tests/bench/bench_twin.py [--quick] [--robot spatial7]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import get_robot
from ffplan.planner.model.twin import get_twin


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--robot", default="spatial7")
    args = ap.parse_args(argv)
    reps = 200 if args.quick else 3000
    r = get_robot(args.robot)
    t0 = time.perf_counter()
    tw = get_twin(r)
    build = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    qs = [r.random_q(rng) for _ in range(reps)]
    b = r.identity_base()
    f_twin = lambda q: (tw.jstar_full(b, q), tw.Z(q))  # noqa: E731
    f_pin = lambda q: (mo.generalized_jacobian(r, q, rows="full"), mo.base_rate_map(r, q))  # noqa: E731
    times = {"twin": [], "pinocchio": []}
    for q in qs:
        for name, f in (("twin", f_twin), ("pinocchio", f_pin)):
            t = time.perf_counter()
            f(q)
            times[name].append(time.perf_counter() - t)
    med = {k: float(np.median(v)) for k, v in times.items()}
    ratio = med["twin"] / med["pinocchio"]
    print(f"robot {args.robot}: twin build {build * 1e3:.0f} ms")
    print(f"J* + Z per evaluation (median of {reps}): twin {med['twin'] * 1e6:.1f} us, "
          f"pinocchio numeric {med['pinocchio'] * 1e6:.1f} us, ratio twin/pinocchio {ratio:.2f}")
    return {"build_s": build, "twin_s": med["twin"], "pinocchio_s": med["pinocchio"], "ratio": ratio}


if __name__ == "__main__":
    main()
