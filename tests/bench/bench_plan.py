"""Benchmark of the OCP planner: ``python tests/bench/bench_plan.py [--quick]``.

For planar3-reach and spatial7-reach (both restore the base attitude) it prints

* cold time: building the NLP (transcription + the cold and warm Ipopt solvers)
  and the first solve, in a process that has built nothing;
* with the NLP built, over new seeded random goals: the whole ``plan()`` call (seed, solve,
  arrays, replay, dense check) beside the Ipopt solve inside it — median and quartiles of
  each, the median of the per-goal ratio whole / solve, and the whole call's CPU time (the
  machine is shared: wall times grow with its load, which is printed) — the iterations, the
  success rate, the largest replay deviations (end effector, attitude) of the solved plans and
  their least dense-check sigma_min between the knots over ``solver.sigma_margin``, and where
  the time outside the solve goes (medians: the seeds made, ``extra.seeds[].time_s``; the
  replay and its checks, ``metrics.replay_time_s``; the rest: request, re-solve triggers,
  arrays);
* the same goals from the straight-line joint guess (iterations, success);
* the same goals warm-started from the solution library, filled with the plans of goals
  :data:`NEAR_M` from each of them (nearest solved plan, primal and dual): whole call and
  solve as above, and the Ipopt iterations against the seed's on the same goals.

Every row gives the whole call beside the solve: what a user waits for against the solver's
share.

``--hessian casadi interval`` compares CasADi's MX derivatives with the
interval-assembled ones and ``--jit off on`` the VM with compiled interval
derivatives (:mod:`ffplan.planner.ocp.compiled`) in one run.

Targets (issue 12): the whole call with the NLP built at most 2x the solve inside it;
planar3-reach whole call <= 30 ms, spatial7-reach <= 400 ms; replay error <= 1e-6.  Times
are wall-clock on whatever the machine is doing; the solve time is Ipopt's
(``metrics.solve_time_s``), the whole call adds the seed, the trajectory arrays, the
pinocchio replay and the dense check.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

NEAR_M = 0.03        # library goals this far from the benchmark's goals (warm-start rows) [m]
GUESS_KINDS = ("warm", "seed", "straight")   # attempts that start from an initial guess


def _goals(name: str, k: int, rng):
    """Seeded random goals: planar3 in the start's PIW interval; spatial7 the end effector of
    a perturbed start configuration (reachable by construction)."""
    from ffplan.planner.model import momentum as mo
    from ffplan.planner.problem.loading import load_problem
    pr = load_problem(name)
    robot = pr.robot_model()
    c0 = pr.start_com()
    out = []
    if robot.planar:
        from ffplan.planner.analysis.piw import planning_piw as piw_result
        res = piw_result(robot, pr.limits.joint)
        k0 = res.piw_component(mo.ee_cm_distance(robot, pr.start.q))
        lo, hi = res.piw_intervals[k0]
        while len(out) < k:
            R, phi = rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)
            g = c0[:2] + R * np.array([np.cos(phi), np.sin(phi)])
            if res.in_piw(g, com=c0):
                out.append(g)
    else:
        while len(out) < k:
            q = np.clip(pr.start.q + rng.normal(scale=0.35, size=robot.n), robot.lower, robot.upper)
            out.append(robot.ee_position(pr.start.base, q))
    return out


def _near(goals, rng):
    """Goals :data:`NEAR_M` from each of ``goals`` in seeded random directions."""
    out = []
    for g in goals:
        d = rng.normal(size=len(g))
        out.append(np.asarray(g) + NEAR_M * d / np.linalg.norm(d))
    return out


def _run(name, goals, *, guess="ompl", warm=False):
    from ffplan.planner.planning.session import Planner
    from ffplan.planner.problem.loading import load_problem
    from ffplan.planner.results.replay import replay
    margin = load_problem(name).solver.sigma_margin
    rows = []
    for g in goals:
        ov = {"goal": {"ee_position": np.asarray(g).tolist()}, "solver": {"initial_guess": guess}}
        session = Planner.default()
        filled = session.library
        if warm:                 # each goal sees the library as filled (not the goals before it)
            session.library = filled.copy()
        t0, c0 = time.perf_counter(), time.process_time()
        p = session.plan(name, ov, time_budget_s=300.0, warm_start=warm)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        session.library = filled
        ok = p.solved
        ee = att = sig = np.nan
        if ok:
            rep = replay(p)
            ee, att = rep.max_ee_dev_m, rep.max_attitude_dev_rad
            if margin > 0:       # sigma_min between the knots (dense check) against the margin
                sig = p.verification["dense_min_sigma"] / margin
        rows.append({"ok": ok, "solve": p.metrics.get("solve_time_s") or np.nan,
                     "it": p.metrics.get("ipopt_iterations") or 0, "plan": wall, "cpu": cpu, "ee": ee,
                     "solve_cpu": sum(a.get("cpu_s", np.nan) for a in p.extra.get("attempts", [])),
                     # iterations from the initial guess, and of the re-solves that add the
                     # singularity margin / torque limits from that solution
                     "it_guess": sum(a.get("iterations", 0) for a in p.extra.get("attempts", [])
                                     if a.get("kind") in GUESS_KINDS),
                     "resolves": [(a.get("kind"), a.get("iterations")) for a in p.extra.get("attempts", [])
                                  if a.get("kind") not in GUESS_KINDS],
                     "att": att, "sig": sig,
                     # the non-solve part of the whole call: the seeds made, the replay and its checks
                     "seed": sum(x.get("time_s", 0.0) for x in p.extra.get("seeds", [])),
                     "replay": p.metrics.get("replay_time_s") or 0.0,
                     "guess": p.metrics.get("guess"), "code": (p.error or {}).get("code")})
    return rows


def _stats(rows):
    ok = [r for r in rows if r["ok"]]
    med = (lambda k: float(np.median([r[k] for r in ok])) if ok else float("nan"))
    quart = (lambda k: tuple(1e3 * np.percentile([r[k] for r in ok], [25, 75])) if ok
             else (float("nan"),) * 2)
    mx = (lambda k: float(np.nanmax([r[k] for r in ok])) if ok else float("nan"))
    ratio = float(np.median([r["plan"] / r["solve"] for r in ok])) if ok else float("nan")
    cpu_ratio = float(np.median([r["cpu"] / r["solve_cpu"] for r in ok])) if ok else float("nan")
    return {"n": len(rows), "ok": len(ok), "solve_ms": 1e3 * med("solve"), "it": med("it"),
            "plan_ms": 1e3 * med("plan"), "cpu_ms": 1e3 * med("cpu"), "plan_q": quart("plan"),
            "solve_q": quart("solve"), "ratio": ratio, "solve_cpu_ms": 1e3 * med("solve_cpu"),
            "cpu_ratio": cpu_ratio, "seed_ms": 1e3 * med("seed"), "replay_ms": 1e3 * med("replay"),
            "other_ms": 1e3 * (float(np.median([r["plan"] - r["solve"] - r["seed"] - r["replay"] for r in ok]))
                               if ok else float("nan")),
            "ee": mx("ee"), "att": mx("att"),
            "sig": float(np.nanmin([r["sig"] for r in ok])) if ok else float("nan"),
            "its": [r["it"] for r in rows], "guesses": [r["guess"] for r in rows],
            "it_guess": med("it_guess"), "its_guess": [r["it_guess"] for r in rows],
            "resolves": [r["resolves"] for r in rows],
            "fails": [r["code"] for r in rows if not r["ok"]]}


def bench(name: str, k: int, seed: int = 0) -> dict:
    from ffplan.planner.planning.session import Planner
    from ffplan.planner.problem.loading import load_problem
    rng = np.random.default_rng(seed)
    goals = _goals(name, k, rng)
    load0 = os.getloadavg()[0]
    Planner.default().builds.clear()
    Planner.default().library.clear()
    n0 = Planner.default().builds.count
    # cold: build + solve of the problem as shipped (OMPL seed)
    t0 = time.perf_counter()
    p = Planner.default().plan(name, time_budget_s=300.0, warm_start=False)
    cold_wall = time.perf_counter() - t0
    build = p.extra["build_time_s"]
    cold = {"build_s": build, "solve_s": p.metrics["solve_time_s"], "it": p.metrics["ipopt_iterations"],
            "plan_s": cold_wall, "seed_s": (p.extra.get("seed") or {}).get("time_s"), "ok": p.solved,
            "nx": p.extra["nx"], "ng": p.extra["ng"], "derivatives": p.extra.get("derivatives")}
    ompl = _stats(_run(name, goals, guess="ompl"))
    straight = _stats(_run(name, goals, guess="straight"))
    # warm: fill the library with the OMPL-seeded plans of goals NEAR_M from the goals, then re-plan
    Planner.default().library.clear()
    _run(name, _near(goals, np.random.default_rng(seed + 100)), guess="ompl")
    warm = _stats(_run(name, goals, guess="ompl", warm=True))
    builds = Planner.default().builds.count - n0
    tracking = tracking_times(name)
    s = load_problem(name)
    return {"name": name, "N": s.horizon.intervals, "cold": cold, "ompl": ompl, "straight": straight,
            "warm": warm, "builds": builds, "load": (load0, os.getloadavg()[0]), "tracking": tracking}


def tracking_times(name: str, repeats: int = 20) -> tuple[float, float] | None:
    """Median wall times [ms] of the seed's resolved-rate tracking of the problem's straight
    start-to-goal path: the compiled law (planning/rate_law.py) and the Python reference
    (planning/seed_tracking.py); None where the compiled law does not apply."""
    from ffplan.planner.planning.path_timing import Polyline
    from ffplan.planner.planning.rate_law import supported, track_path_compiled
    from ffplan.planner.planning.seed_tracking import track_path
    from ffplan.planner.planning.seed_trajectory import seed_margin
    from ffplan.planner.problem.loading import load_problem
    pr = load_problem(name)
    r = pr.robot_model()
    if not supported(r):
        return None
    path = Polyline(np.vstack([r.ee_position(pr.start.base, pr.start.q), pr.goal.ee_position]))
    m = seed_margin(pr)
    out = []
    for f in (track_path_compiled, track_path):
        f(pr, r, path, m)
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            f(pr, r, path, m)
            ts.append(time.perf_counter() - t0)
        out.append(1e3 * float(np.median(ts)))
    return out[0], out[1]


def _side_by_side(x) -> str:
    """Whole call and solve: medians, quartiles, the median per-goal ratio; the same in CPU time."""
    return (f"whole call {x['plan_ms']:.1f} ms [{x['plan_q'][0]:.1f}, {x['plan_q'][1]:.1f}] | solve "
            f"{x['solve_ms']:.1f} ms [{x['solve_q'][0]:.1f}, {x['solve_q'][1]:.1f}] | ratio "
            f"{x['ratio']:.2f}x | CPU: whole call {x['cpu_ms']:.1f} ms, solve {x['solve_cpu_ms']:.1f} ms, "
            f"ratio {x['cpu_ratio']:.2f}x; outside the solve (medians): seed {x['seed_ms']:.1f} ms, replay "
            f"and checks {x['replay_ms']:.1f} ms, the rest {x['other_ms']:.1f} ms")


def _print(r):
    c, o, s, w = r["cold"], r["ompl"], r["straight"], r["warm"]
    print(f"\n== {r['name']} (N = {r['N']}, nx = {c['nx']}, ng = {c['ng']}), load average "
          f"{r['load'][0]:.2f} before, {r['load'][1]:.2f} after (2 cores)")
    print(f"  cold: build {c['build_s']:.2f} s + solve {c['solve_s'] * 1e3:.0f} ms ({c['it']} it), "
          f"seed {c['seed_s'] or float('nan'):.2f} s, whole plan {c['plan_s']:.2f} s, solved {c['ok']}")
    print("  (medians [quartiles] over the solved goals; ratio: median of whole call / solve per goal)")
    print(f"  NLP built, new goals, OMPL seed:     {o['ok']}/{o['n']} solved, {_side_by_side(o)}, "
          f"median {o['it']:.0f} it, max replay dev ee {o['ee']:.1e} m att {o['att']:.1e} rad, "
          f"worst dense sigma_min / margin {o['sig']:.3f}  fails {o['fails']}")
    print(f"  NLP built, new goals, straight line: {s['ok']}/{s['n']} solved, median solve "
          f"{s['solve_ms']:.1f} ms, median {s['it']:.0f} it  fails {s['fails']}")
    n_warm = sum(g == "warm" for g in w["guesses"])
    print(f"  warm start from the library ({NEAR_M:g} m neighbours): {w['ok']}/{w['n']} solved "
          f"({n_warm} from the library), {_side_by_side(w)}, median {w['it']:.0f} it vs "
          f"{o['it']:.0f} from the seed (per goal: {w['its']} vs {o['its']}), "
          f"max replay dev ee {w['ee']:.1e} m att {w['att']:.1e} rad")
    print(f"  Ipopt iterations from the initial guess only: warm start {w['it_guess']:.0f} vs seed "
          f"{o['it_guess']:.0f} (per goal {w['its_guess']} vs {o['its_guess']}); re-solves after "
          f"it (kind, iterations): warm {w['resolves']}, seed {o['resolves']}")
    print(f"  NLP builds in the whole run: {r['builds']} (one structure: cold + warm solver)")
    if r.get("tracking"):
        c, p = r["tracking"]
        print(f"  seed tracking of the shipped path: compiled {c:.2f} ms, Python reference {p:.2f} ms "
              f"({p / c:.1f}x)")
    d = r["cold"].get("derivatives") or {}
    print(f"  derivatives: {d.get('hessian')} Hessian, {d.get('jacobian')} Jacobian, evaluated by "
          f"{d.get('eval')}" + (f" (compile {d['compile_s']:.1f} s, compiled now {d['compiled_now']})"
                                 if d.get("eval") == "compiled" else ""))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a CI smoke: few planar3-reach goals only "
                    "(spatial7-reach's cold NLP builds alone take minutes without a compiler)")
    ap.add_argument("--problems", nargs="*", default=None, help="default: planar3-reach spatial7-reach")
    ap.add_argument("--hessian", nargs="*", default=None, choices=["interval", "casadi"],
                    help="derivatives (Hessian of the Lagrangian, constraint Jacobian, gradient): "
                         "'interval' (assembled from interval blocks, the default) and/or 'casadi' "
                         "(CasADi's MX ones); several: compared in one run")
    ap.add_argument("--jit", nargs="*", default=None, choices=["off", "on", "O0", "O1"],
                    help="compiled interval derivatives (ffplan.planner.ocp.compiled): 'off' "
                         "(CasADi's VM) and/or 'on' (compiled before solving at the best level, "
                         "DEFAULT_FLAGS), 'O0' / 'O1' (at that level; the default FFPLAN_JIT=auto "
                         "compiles in the background, both levels in turn; cached on disk: the first "
                         "build at a level includes its compile time)")
    ap.add_argument("--goals", type=int, default=None, help="goals per problem (default 20 planar, 6 spatial)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the goals")
    args = ap.parse_args(argv)
    if args.problems is None:
        args.problems = ["planar3-reach"] if args.quick else ["planar3-reach", "spatial7-reach"]
    import logging
    logging.basicConfig(level=logging.ERROR)
    from ffplan.planner.ocp import compiled, gauss
    k = {"planar3-reach": 2 if args.quick else 20, "spatial7-reach": 1 if args.quick else 6}
    if args.goals:
        k = {name: args.goals for name in args.problems}
    out = []
    jits = args.jit or ["on" if compiled.enabled() else "off"]
    for hess in args.hessian or [gauss.HESSIAN]:
        gauss.HESSIAN = gauss.JACOBIAN = hess
        for jit in jits:
            if hess == "casadi" and jit != "off":
                continue                 # the compiled functions are the interval ones
            compiled.set_mode(jit != "off")
            compiled.DEFAULT_FLAGS = (tuple(compiled.LEVELS[-1]) if jit in ("on", "off")
                                      else (f"-{jit}",) + tuple(compiled.LEVELS[-1][1:]))
            for name in args.problems:
                r = bench(name, k.get(name, 3 if args.quick else 10), seed=args.seed)
                r["name"] += f" [derivatives {hess}, jit {jit}]"
                _print(r)
                out.append(r)
    return 0 if all(r["ompl"]["ok"] > 0 for r in out) else 1


if __name__ == "__main__":
    sys.exit(main())
