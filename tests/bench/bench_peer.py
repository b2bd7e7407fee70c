"""Peer benchmark: ffplan's OCP vs crocoddyl's FDDP on the free-floating spatial reaches.

``python tests/bench/bench_peer.py [--quick] [--peer-python PATH]``

In one run, on the same problem files (spatial6-reach, spatial7-reach), it
prints for each planner the whole call first (ours: the ``plan()`` call with the NLP built and,
where a C compiler is found, its derivatives compiled at the best level before the timed calls —
seed, solve, arrays, replay, dense check; crocoddyl's: its problem set-up plus solve), then
the solve time and the end-effector residual at the goal *after replay* (ours: the plan's knots re-integrated with pinocchio,
:func:`ffplan.planner.model.simulate.free_floating`; crocoddyl's: its torques re-integrated
with ``pin.aba`` and RK4, see ``peer_crocoddyl.py``).

The peer runs in its own environment (crocoddyl 3.2.1 needs pin 4.0.0,
docs/benchmarks.md): ``bash tests/bench/setup_peer.sh`` makes ``.venv-peer``; or point
``--peer-python`` / ``FFPLAN_PEER_PYTHON`` at another interpreter.  Without
one the peer rows say so and the run still reports ours.

The two formulations differ, and the table says how: ours is an NLP with the
goal as an equality constraint, rest-to-rest, joint/rate limits and (for
spatial7-reach) the base attitude restored at the end; crocoddyl's is the
usual unconstrained FDDP with a terminal penalty (weight 1e6) and no attitude
goal, so it leaves a residual of order 1/weight.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
PROBLEMS = ["spatial6-reach", "spatial7-reach"]


def ours(name: str, repeats: int) -> dict:
    from ffplan.planner.planning import session
    from ffplan.planner.problem.loading import load_problem
    from ffplan.planner.model.robot import get_robot
    from ffplan.planner.model.simulate import free_floating
    pr = load_problem(name)
    t0 = time.perf_counter()
    p = session.plan(name, warm_start=False)
    cold = time.perf_counter() - t0
    solves, wholes = [p.metrics["solve_time_s"]], []
    for _ in range(max(repeats - 1, 1)):   # NLP built: the same problem again, no library warm start
        t0 = time.perf_counter()
        q = session.plan(name, warm_start=False)
        wholes.append(time.perf_counter() - t0)
        solves.append(q.metrics["solve_time_s"])
    robot = get_robot(pr.robot)
    ff = free_floating(robot, p.t, p.q, p.qd, p.base[0], substeps=40)
    res = float(np.linalg.norm(ff.ee[-1] - np.asarray(pr.goal.ee_position)))
    return {"planner": "ffplan OCP (CasADi + Ipopt)", "status": p.status, "cold_s": cold,
            "solve_s": float(np.median(solves)), "whole_s": float(np.median(wholes)),
            "iterations": p.metrics["ipopt_iterations"],
            "ee_residual_replayed_m": res, "duration_s": float(p.t[-1])}


def peer(name: str, python: str | None, duration: float | None = None) -> dict:
    """crocoddyl on ``name`` in its own interpreter; ``duration``: the horizon [s] (ours, where
    the problem's duration is a range that ffplan optimises)."""
    if not python or not Path(python).exists():
        return {"planner": "crocoddyl FDDP", "status": "not run: no peer environment "
                "(bash tests/bench/setup_peer.sh)"}
    extra = [] if duration is None else ["--duration", repr(duration)]
    out = subprocess.run([python, str(HERE / "peer_crocoddyl.py"), name, "--json", *extra], capture_output=True,
                         text=True, timeout=600, cwd=REPO)
    if out.returncode != 0:
        return {"planner": "crocoddyl FDDP", "status": f"failed: {out.stderr.strip()[-300:]}"}
    r = json.loads(out.stdout)[0]
    r["planner"] = r.pop("solver")
    r["status"] = "converged" if r.get("converged") else "maxiter"
    r["cold_s"] = r["build_s"] + r["solve_s"]
    r["whole_s"] = r["build_s"] + r["solve_s"]     # its problem set-up plus solve
    return r


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="one problem, one repeat")
    ap.add_argument("--peer-python", default=os.environ.get("FFPLAN_PEER_PYTHON",
                                                            str(REPO / ".venv-peer" / "bin" / "python")))
    args = ap.parse_args(argv)
    from ffplan.planner.ocp import compiled
    if compiled.enabled():     # compiled before the timed calls (the default compiles in the background)
        compiled.set_mode(True)
    names = PROBLEMS[:1] if args.quick else PROBLEMS
    rows = []
    for name in names:
        o = ours(name, 1 if args.quick else 3)
        for r in (o, peer(name, args.peer_python, o["duration_s"])):     # the same horizon
            r["problem"] = name
            rows.append(r)
    horizons = ", ".join(f"{r['problem']} {r['duration_s']:.3f} s" for r in rows if "duration_s" in r)
    print(f"load average {os.getloadavg()[0]:.2f} (2 cores); crocoddyl gets ffplan's final duration ({horizons})")
    print(f"{'problem':15s} {'planner':30s} {'status':10s} {'whole call [ms]':>15s} {'solve [ms]':>10s} "
          f"{'cold [s]':>9s} {'iter':>5s} {'replayed ee residual [m]':>25s}")
    for r in rows:
        if "solve_s" not in r:
            print(f"{r['problem']:15s} {r['planner']:30s} {r['status']}")
            continue
        print(f"{r['problem']:15s} {r['planner']:30s} {r['status']:10s} {r['whole_s'] * 1e3:15.0f} "
              f"{r['solve_s'] * 1e3:10.0f} "
              f"{r['cold_s']:9.2f} {r['iterations']:5d} {r['ee_residual_replayed_m']:25.2e}")
    return rows


if __name__ == "__main__":
    main()
