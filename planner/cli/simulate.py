"""``ffplan simulate PLAN.json``: fly a plan with one of the paper's controllers (Sec. VI).

The plan's trajectory is executed on the torque-level rigid-body dynamics
(pinocchio ``aba``, RK4, fixed step) under a closed-loop controller, with
optional model error and actuator saturation; the report compares tracking
errors, torques and jet usage with the plan's own figures
(:func:`ffplan.planner.sim.execute.execute`).

Exit code 0 when the run ends (whatever its errors: they are the result),
2 for an invalid plan file or option.
"""
from __future__ import annotations

import json
import math

from ffplan.planner.cli.paths import check_output
from ffplan.planner.cli.progress import Stages
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.results.plan import Plan, json_safe, write_json_atomic
from ffplan.planner.sim import control as ctl
from ffplan.planner.sim import execute as ex
from ffplan.planner.viz.figures import plot_execution


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="execute a plan in closed loop on the torque-level dynamics",
        description="Execute PLAN with a controller of the paper's Sec. VI on the full rigid-body "
                    "dynamics (pinocchio aba + RK4 at a fixed step, zero-order-hold control): "
                    "computed torque with H*, c* (free-floating, joint space); resolved rate / "
                    "resolved acceleration through J* (free-floating, inertial end point); the "
                    "transposed-Jacobian law of eq. 24 (regulates to the goal from the plan's start); "
                    "coordinated spacecraft/manipulator control of eq. 18 (jets + joints). Reports "
                    "tracking errors, torques and jet usage against the plan's own figures.")
    p.add_argument("plan", metavar="PLAN", help="plan JSON file (schema ffplan/plan@1)")
    p.add_argument("--controller", choices=ctl.CONTROLLERS, default=None,
                   help="default: computed-torque (free-floating plan), coordinated (free-flying)")
    p.add_argument("--model-error", type=float, default=0.0, metavar="FRAC",
                   help="controller's masses and inertias off by this fraction, e.g. 0.05 (default 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the model-error signs (default 0)")
    p.add_argument("--dt", type=float, default=1e-3, metavar="S", help="integration / control step [s]")
    p.add_argument("--settle", type=float, default=None, metavar="S",
                   help="time simulated after the plan ends [s] (default 0; 15 for transposed-jacobian)")
    p.add_argument("--no-saturation", action="store_true", help="do not clip joint torques to the URDF limits")
    p.add_argument("--max-thrust", type=float, default=None, metavar="N", help="per-axis jet force limit [N]")
    p.add_argument("--max-jet-torque", type=float, default=None, metavar="NM",
                   help="per-axis jet torque limit [N m]")
    p.add_argument("--gain", action="append", default=[], metavar="K=V",
                   help="controller gain, e.g. --gain kp=100 --gain kd=20 (repeatable)")
    p.add_argument("--plot", metavar="FILE.png", help="write a figure of the run")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("-o", "--output", metavar="FILE.json", help="also write the result with its traces")
    p.set_defaults(func=run)


def _gains(items) -> dict:
    out = {}
    for it in items:
        k, sep, v = it.partition("=")
        if not sep or not k:
            raise InvalidRequestError("a gain is K=V", field="--gain", value=it, allowed="name=number")
        low = v.strip().lower()
        if low in ("true", "false"):
            out[k.strip()] = low == "true"
            continue
        try:
            out[k.strip()] = float(v)
        except ValueError:
            try:
                out[k.strip()] = [float(x) for x in json.loads(v)]
            except (ValueError, TypeError) as exc:
                raise InvalidRequestError("a gain value is a number or a JSON list of numbers",
                                          field="--gain", value=it, allowed="name=number") from exc
    return out


def _fmt(x, unit="") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, bool):
        return str(x).lower()
    return f"{x:.4g}{unit}"


def _text(path, res) -> str:
    m = res.metrics
    lines = [f"{path}: {res.problem} ({res.mode}) flown with {res.controller}"
             f"{f', model error {res.model_error:g}' if res.model_error else ''}, dt {res.dt:g} s, "
             f"{m['simulated_s']:.4g} s simulated in {m['wall_time_s']:.3g} s"
             f"{' — DIVERGED' if m['diverged'] else ''}"]
    if res.target is not None:
        lines.append(f"  target (regulated)        {[round(x, 4) for x in res.target]}")
    lines += [
        f"  final ee error            {_fmt(m['final_ee_error_m'], ' m')} vs plan end; "
        f"{_fmt(m['final_goal_error_m'], ' m')} vs goal",
        f"  final base attitude error {_fmt(m['final_attitude_error_rad'], ' rad')}",
        f"  max tracking error        ee {_fmt(m['max_ee_tracking_error_m'], ' m')}, attitude "
        f"{_fmt(m['max_attitude_tracking_error_rad'], ' rad')} (during the plan)",
        f"  end state                 |qd| {_fmt(m['final_speed'], ' rad/s')}, ee speed "
        f"{_fmt(m['final_ee_speed'], ' m/s')}, ee moved {_fmt(m['ee_drift_last_1s_m'], ' m')} in the last 1 s",
        f"  joint torque              ∫|tau|² dt {_fmt(m['effort_tau'])} (plan {_fmt(m['plan_effort_tau'])}); "
        f"max |tau| {_fmt(m['max_abs_tau'], ' N m')} (plan {_fmt(m['plan_max_abs_tau'], ' N m')})",
        f"  effort                    ∫|qdd|² dt {_fmt(m['effort_qdd'])} (plan {_fmt(m['plan_effort_qdd'])}, "
        f"claimed {_fmt(m['plan_effort_claimed'])})",
        f"  jets                      fuel ∫|w|_1 {_fmt(m['fuel'])} (linear {_fmt(m['fuel_linear'])}, angular "
        f"{_fmt(m['fuel_angular'])}); plan {_fmt(m['plan_fuel_id'])}, claimed {_fmt(m['plan_fuel_claimed'])}",
        f"  saturated                 {100 * m['saturated_fraction']:.3g} % of steps; joint-limit excursion "
        f"{_fmt(m['max_joint_limit_violation_rad'], ' rad')}",
    ]
    return "\n".join(lines)


def run(args) -> int:
    for name, val in (("--dt", args.dt),):
        if not (math.isfinite(val) and val > 0):
            raise InvalidRequestError(f"{name} must be a positive number", field=name, value=val, allowed="> 0")
    if not (math.isfinite(args.model_error) and 0 <= args.model_error < 1):
        raise InvalidRequestError("--model-error must be a fraction in [0, 1)", field="--model-error",
                                  value=args.model_error, allowed="0 <= FRAC < 1")
    for name, val in (("--settle", args.settle), ("--max-thrust", args.max_thrust),
                      ("--max-jet-torque", args.max_jet_torque)):
        if val is not None and not (math.isfinite(val) and val >= 0):
            raise InvalidRequestError(f"{name} must be a number >= 0", field=name, value=val, allowed=">= 0")
    check_output(args.output, "-o")
    check_output(args.plot, "--plot")
    gains = _gains(args.gain)
    with Stages("simulate", total=2 + bool(args.plot)) as st:
        with st.stage(f"loading {args.plan}"):
            plan = Plan.load(args.plan)
        T = float(plan.t[-1] - plan.t[0]) if len(plan.t) else 0.0
        with st.stage(f"flying the {T:.3g} s plan with {args.controller or 'the default controller'} "
                      f"at dt {args.dt:g} s (+ settle {args.settle if args.settle is not None else 'default'})"):
            res = ex.execute(plan, args.controller, model_error=args.model_error, seed=args.seed,
                             dt=args.dt, settle=args.settle, saturate=not args.no_saturation,
                             thrust_limit=args.max_thrust, jet_torque_limit=args.max_jet_torque,
                             gains=gains)
            if args.output:
                write_json_atomic(args.output, res.to_dict(traces=True))
        if args.plot:
            with st.stage(f"figure {args.plot}"):
                plot_execution(res, plan, args.plot)
    if args.json:
        print(json.dumps(json_safe(res.to_dict()), allow_nan=False))
    else:
        print(_text(args.plan, res))
        if args.plot:
            print(f"  figure                    {args.plot}")
    return 0
