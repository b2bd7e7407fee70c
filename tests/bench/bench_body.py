"""Benchmark of the arm-body clearance (issue 13): ``python tests/bench/bench_body.py [--quick]``.

Prints, with the NLP built and ``warm_start=False`` (medians of whole ``plan()`` calls):

* the dense check's body-clearance part on one plan of planar3-edm and spatial7-reach (the
  exact segment-box distances of every sample, :func:`ffplan.planner.model.body.box_distances`);
* spatial7-reach with the default margin on (0.02 m, its rows in the OCP from the start; on
  in ffplan for spatial robots, off for planar ones, docs/problems.md) against
  ``limits.body_clearance_m = false``;
* seeded reachable planar3-edm goals (``tests/reach_goals_util.py``, seed 13), and with
  ``--spatial-goals N`` as many spatial7-reach goals (joint targets whose arm keeps the margin
  from the body, ``reach_goals_util``), with the default margin off and on (the bench turns it
  on and off for both kinds of robot, whatever ffplan's default): solved counts, how many
  plans with the margin off come closer than it, the least dense clearance of the solved plans
  with it, and how many goals lie inside the body box at the start base pose (no plan can
  keep a margin there).
  ``--quick``: 2 planar goals, no spatial7.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

GOALS_SEED = 13
BUDGET_S = 120.0


def _dense_body_ms(p, problem) -> tuple[float, int]:
    """Wall time [ms] of the dense check's body-clearance part on plan ``p`` (its samples: 10 a
    knot interval, as the dense check takes them) and the number of samples."""
    from body_util import dense_joints

    from ffplan.planner.model.body import body_clearances
    robot = problem.robot_model()
    t, Q = dense_joints(p)
    body_clearances(robot, Q)
    t0 = time.perf_counter()
    for _ in range(5):
        body_clearances(robot, Q)
    return (time.perf_counter() - t0) / 5 * 1e3, len(t)


def _calls(planner, name, over, k):
    out = []
    for _ in range(k):
        t0 = time.perf_counter()
        p = planner.plan(name, over, time_budget_s=BUDGET_S, warm_start=False)
        out.append((time.perf_counter() - t0, p))
    return out


def _default_margin(on: bool) -> None:
    """Turn the default arm-body margin on (BODY_CLEARANCE_M) or off for every robot."""
    from ffplan.planner.problem import validation as V
    for root in V.DEFAULT_BODY_CLEARANCE_M:
        V.DEFAULT_BODY_CLEARANCE_M[root] = V.BODY_CLEARANCE_M if on else None


def spatial(planner, k: int) -> None:
    _default_margin(True)
    for label, over in (("default margin 0.02 m turned on", None),
                        ("limits.body_clearance_m = false", {"limits": {"body_clearance_m": False}})):
        planner.plan("spatial7-reach", over, time_budget_s=BUDGET_S, warm_start=False)   # build
        rows = _calls(planner, "spatial7-reach", over, k)
        p = rows[-1][1]
        print(f"spatial7-reach, {label}: whole call median {np.median([r[0] for r in rows]):.2f} s over {k}, "
              f"{p.status}, {p.extra['ng']} constraint rows, dense body clearance "
              f"{p.verification.get('dense_min_body_clearance_m')}")
    _default_margin(False)


def _inside_body(name: str, goals) -> int:
    """How many ``goals`` lie inside the robot's body box with the base at its start pose."""
    from ffplan.planner.model.body import base_box, box_distances
    from ffplan.planner.problem.loading import load_problem
    pr = load_problem(name)
    robot = pr.robot_model()
    box, b0 = base_box(robot), np.asarray(pr.start.base, dtype=float)
    d = 2 if robot.planar else 3
    X = np.zeros((len(goals), 3))
    X[:, :d] = (np.asarray(goals, dtype=float) - b0[:d]) @ robot.base_rotation(b0)[:d, :d]
    return int(np.sum(box_distances(box, X, X) == 0.0))


def goals_with_and_without(planner, name: str, n: int, body_margin: float | None = None) -> None:
    """``n`` seeded reachable goals of ``name`` with the default margin off, then on
    (``body_margin`` [m]: only joint targets whose arm keeps it from the body,
    ``tests/reach_goals_util.py``)."""
    from reach_goals_util import reachable_goals
    goals = reachable_goals(name, n, GOALS_SEED, body_margin=body_margin)
    out = {}
    for on in (False, True):
        _default_margin(on)
        rows = []
        for g in goals:
            t0 = time.perf_counter()
            p = planner.plan(name, {"goal": {"ee_position": list(map(float, g))}},
                             time_budget_s=BUDGET_S if "planar" in name else None, warm_start=False)
            rows.append((p.solved, time.perf_counter() - t0, (p.error or {}).get("code"),
                         _plan_clearance(p) if p.solved else None))
        out[on] = rows
    _default_margin(False)
    off, on = out[False], out[True]
    from ffplan.planner.problem import validation as V
    drawn = "" if body_margin is None else f", joint targets {body_margin:g} m clear of the body"
    print(f"{name}, {n} seeded reachable goals (seed {GOALS_SEED}{drawn}): margin off {sum(r[0] for r in off)}/{n} "
          f"solved, median call {np.median([r[1] for r in off]) * 1e3:.0f} ms, "
          f"{sum(r[3] < V.BODY_CLEARANCE_M for r in off if r[0])} closer than the margin; default margin on "
          f"{sum(r[0] for r in on)}/{n} solved, median call {np.median([r[1] for r in on]) * 1e3:.0f} ms; "
          f"least dense clearance of the solved plans {_least([r[3] for r in on if r[0]])} m; failures "
          f"{[r[2] for r in on if not r[0]]}; {_inside_body(name, goals)} goals inside the "
          f"body box at the start base pose", flush=True)


def _plan_clearance(p) -> float:
    """A plan's least arm-body clearance [m] at the dense check's samples (also with the margin off)."""
    from body_util import dense_joints

    from ffplan.planner.model.body import body_clearances
    from ffplan.planner.problem.loading import load_problem
    return float(body_clearances(load_problem(p.problem).robot_model(), dense_joints(p)[1]).min())


def _least(xs):
    xs = [x for x in xs if x is not None]
    return f"{min(xs):.4f}" if xs else "-"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 planar goals, no spatial7")
    ap.add_argument("--goals", type=int, default=20, help="planar3-edm goals")
    ap.add_argument("--spatial-goals", type=int, default=0, help="spatial7-reach goals (each "
                    "failed plan spends the problem's 30 s budget)")
    ap.add_argument("--any-targets", action="store_true", help="spatial7 goals from any joint "
                    "targets, also those whose arm is in or near the body (as before 2026-12-23, third session)")
    ap.add_argument("--skip-planar", action="store_true", help="no planar3-edm goals")
    args = ap.parse_args(argv)
    import logging
    logging.basicConfig(level=logging.ERROR)
    from ffplan.planner.planning.session import Planner
    from ffplan.planner.problem.loading import load_problem
    _default_margin(False)
    print(f"load average {os.getloadavg()[0]:.2f} (2 cores)")
    planner = Planner.default()
    for name in ("planar3-edm",) + (() if args.quick else ("spatial7-reach",)):
        p = planner.plan(name, time_budget_s=BUDGET_S, warm_start=False)
        ms, k = _dense_body_ms(p, load_problem(name))
        print(f"dense check, body clearance of {name}'s plan: {ms:.1f} ms for {k} samples")
    if not args.quick:
        spatial(planner, 3)
    if not args.skip_planar:
        goals_with_and_without(planner, "planar3-edm", 2 if args.quick else args.goals)
    if args.spatial_goals and not args.quick:
        from ffplan.planner.problem import validation as V
        goals_with_and_without(planner, "spatial7-reach", args.spatial_goals,
                               body_margin=None if args.any_targets else V.BODY_CLEARANCE_M)
    print(f"load average {os.getloadavg()[0]:.2f} after")
    return 0


if __name__ == "__main__":
    sys.exit(main())
