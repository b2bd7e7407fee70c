"""Benchmark of duration ranges on seeded reachable goals:
``python tests/bench/bench_duration_range.py [--planar N] [--spatial N] [--seed S] [--any-targets]``.

For planar3-reach and spatial7-reach as shipped (``horizon.duration = {min, max}``, a free
final time with a time weight) it plans ``N`` seeded reachable goals
(``tests/reach_goals_util.py``: end points of zero-momentum motions to joint angles drawn
uniformly inside the joint limits, base attitude restored; with the robot's default arm-body
margin, :data:`~ffplan.planner.problem.validation.DEFAULT_BODY_CLEARANCE_M`, joint targets
whose arm comes closer than it to the spacecraft body are redrawn: the fair set for a planner
that keeps the margin; ``--any-targets`` draws them all, as before), each with only ``goal.ee_position``
overridden and the problem's own budget, in one planning session (so later goals may be
warm-started from earlier ones, as in a service).  Every solved plan was replayed with
pinocchio by the planner; this script replays it again from its JSON.  It prints the solved
rate, the failures by code, and the distributions (median, quartiles, max) of the chosen
duration, the whole call, the Ipopt solve and the iterations, and how many solved plans pass
through the spacecraft's body box or within 0.02 m of it (``--body-off``: planned with
``limits.body_clearance_m = false``).  Every failure is classified: the step that failed
(first solve, sigma / torque re-solve, the verify step's checks, this script's replay), its
code, its Ipopt runs and its message.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

BODY_MARGIN_M = 0.02      # the spatial default arm-body margin (validation.BODY_CLEARANCE_M) [m]
STEPS = {"sigma": "sigma re-solve", "torque": "torque re-solve", "torque-tighten": "torque tightening",
         "sigma-raise": "raised margin"}


def _q(x) -> str:
    x = np.asarray([v for v in x if v is not None], dtype=float)
    if not len(x):
        return "-"
    a, b, c = np.percentile(x, [25, 50, 75])
    return f"median {b:.3g} [q1 {a:.3g}, q3 {c:.3g}], max {x.max():.3g}"


def _through_body(p) -> float:
    """The least distance [m] of a plan's arm from its spacecraft's body box over 10 samples a
    knot interval (joints interpolated linearly), the dense check's measure."""
    from body_util import dense_joints

    from ffplan.planner.model.body import body_clearances
    from ffplan.planner.problem.loading import load_problem
    robot = load_problem(p.problem).robot_model()
    _, Q = dense_joints(p)
    return float(body_clearances(robot, Q).min())


def goal_margin(name: str, any_targets: bool) -> float | None:
    """The ``body_margin`` [m] of the goals drawn for ``name``: its robot's default arm-body
    margin (None: none, or ``any_targets``)."""
    from ffplan.planner.problem.loading import load_problem
    from ffplan.planner.problem.validation import DEFAULT_BODY_CLEARANCE_M
    return None if any_targets else DEFAULT_BODY_CLEARANCE_M.get(load_problem(name).robot_model().root)


def _runs(attempts) -> str:
    """The Ipopt runs of a plan, ``kind:status/iterations`` each."""
    return ", ".join(f"{a.get('kind')}:{a.get('status')}/{a.get('iterations')}" for a in attempts)


def failed_step(p, replayed: bool) -> str:
    """Which step of a failed plan failed: its last Ipopt run's kind (the first solve: a seed,
    warm or straight start), the verify step's checks, or this script's replay."""
    if p.solved:
        return "replay" if not replayed else "-"
    if p.error and "failed its checks" in p.error.get("message", ""):
        return "checks (dense)"
    att = p.extra.get("attempts") or [{}]
    return STEPS.get(att[-1].get("kind"), "first solve")


def bench(name: str, n: int, seed: int, body_off: bool = False, any_targets: bool = False) -> None:
    from reach_goals_util import reachable_goals

    from ffplan.planner.planning.session import Planner
    from ffplan.planner.results.plan import Plan
    from ffplan.planner.results.replay import replay
    margin = goal_margin(name, any_targets)
    goals = reachable_goals(name, n, seed, body_margin=margin)
    print(f"{name}: {n} goals, seed {seed}, joint targets kept at body_margin {margin} m", flush=True)
    planner = Planner()
    rows, codes, fails = [], {}, []
    for i, g in enumerate(goals):
        t0 = time.perf_counter()
        over = {"goal": {"ee_position": g}} | ({"limits": {"body_clearance_m": False}} if body_off else {})
        p = planner.plan(name, over)
        wall = time.perf_counter() - t0
        ok = p.solved and replay(Plan.from_dict(json.loads(p.to_json()))).passed
        m = p.metrics
        code = None if ok else (p.error or {}).get("code", "REPLAY")
        codes[code] = codes.get(code, 0) + 1
        if not ok:
            fails.append((i, failed_step(p, ok), code, p.extra.get("attempts", []),
                          (p.error or {}).get("message", "")))
        rows.append((ok, m.get("duration_s"), wall, m.get("solve_time_s"), m.get("ipopt_iterations"),
                     p.extra.get("setup_time_s"), _through_body(p) if ok else None))
        print(f"  {name} #{i}: {'solved' if ok else code} T {m.get('duration_s') or 0:.2f} s, "
              f"call {wall:.2f} s (set-up {p.extra.get('setup_time_s') or 0:.2f} s), "
              f"solve {m.get('solve_time_s') or 0:.2f} s, {m.get('ipopt_iterations')} it, "
              f"guess {m.get('guess')}, runs [{_runs(p.extra.get('attempts', []))}]"
              + ("" if ok else f" [{(p.error or {}).get('message', '')[:240]}]"), flush=True)
    solved = [r for r in rows if r[0]]
    print(f"{name}: {len(solved)}/{n} solved and replayed ({100 * len(solved) / n:.0f} %); "
          f"outcomes {codes}; load {os.getloadavg()[0]:.1f}")
    print(f"  duration [s] (solved): {_q([r[1] for r in solved])}")
    print(f"  whole call [s] (all, set-up excluded): {_q([r[2] - (r[5] or 0) for r in rows])}")
    print(f"  Ipopt solve [s] (all): {_q([r[3] for r in rows])}")
    print(f"  Ipopt iterations (all): {_q([r[4] for r in rows])}")
    cl = [r[6] for r in solved]
    print(f"  arm-body clearance of the solved plans (dense): {sum(c <= 0 for c in cl)} pass through the body "
          f"box, {sum(c < BODY_MARGIN_M for c in cl)} come within {BODY_MARGIN_M:g} m"
          + (" (limits.body_clearance_m = false)" if body_off else ""))
    for i, step, code, att, msg in fails:
        print(f"  failure #{i}: {step}, {code}; runs [{_runs(att)}]; {msg[:300]}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planar", type=int, default=50)
    ap.add_argument("--spatial", type=int, default=30)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--quick", action="store_true", help="2 planar3 goals, no spatial7 (the suite's smoke run)")
    ap.add_argument("--body-off", action="store_true", help="limits.body_clearance_m = false (the spatial "
                    "default margin off), to count the plans that then pass through the body")
    ap.add_argument("--any-targets", action="store_true", help="draw joint targets anywhere inside the "
                    "joint limits, also those whose arm comes within the default margin of the body")
    a = ap.parse_args(argv)
    if a.quick:
        a.planar, a.spatial = 2, 0
    if a.planar:
        bench("planar3-reach", a.planar, a.seed, a.body_off, a.any_targets)
    if a.spatial:
        bench("spatial7-reach", a.spatial, a.seed, a.body_off, a.any_targets)
    return 0


if __name__ == "__main__":
    sys.exit(main())
