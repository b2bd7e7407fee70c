"""``ffplan problems [--json] [--show NAME]``: the shipped problems.

::

    ffplan problems            # one line per problem: name, robot, mode, objective, description
    ffplan problems --json     # [{"name", "description", "robot", "mode", "objective"}, ...]
    ffplan problems --show planar3-reach [--set k=v ...]   # the validated problem as JSON
"""
from __future__ import annotations

import json

from ffplan.planner.errors import FFPlanError
from ffplan.planner.problem.loading import list_problems, load_problem, parse_set


def add_parser(sub) -> None:
    p = sub.add_parser("problems", help="list the shipped problems",
                       description="List the problems shipped in problems/*.toml (name and a "
                                   "one-line description), or show one validated problem.")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--show", metavar="PROBLEM",
                   help="print this problem (name or path) after validation, as JSON")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override for --show, e.g. goal.ee_position=[1.2,0.4]")
    p.set_defaults(func=run)


def _summary(name: str, desc: str) -> dict:
    entry = {"name": name, "description": desc}
    try:
        p = load_problem(name)
        entry.update(robot=p.robot if isinstance(p.robot, str) else p.robot_model().name,
                     mode=p.mode, objective=p.objective.type)
    except FFPlanError as exc:           # a broken shipped file is listed with its error
        entry["error"] = exc.to_dict()
    return entry


def run(args) -> int:
    if args.show:
        p = load_problem(args.show, parse_set(args.set) or None)
        print(json.dumps(p.to_dict(), indent=2))
        return 0
    entries = [_summary(n, d) for n, d in list_problems()]
    if args.json:
        print(json.dumps(entries, indent=2))
    else:
        w = max((len(e["name"]) for e in entries), default=4)
        for e in entries:
            if "error" in e:
                print(f"{e['name']:<{w}}  INVALID: {e['error']['message']}")
            else:
                print(f"{e['name']:<{w}}  {e['robot']:<9} {e['mode']:<14} {e['objective']:<9} "
                      f"{e['description']}")
    return 1 if any("error" in e for e in entries) else 0
