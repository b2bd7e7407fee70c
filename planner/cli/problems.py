"""``ffplan problems [--json] [--show NAME]``: the shipped problems.

::

    ffplan problems            # one line per problem: name, robot, mode, objective, description
    ffplan problems --json     # [{"name", "description", "robot", "mode", "objective"}, ...]
    ffplan problems --show planar3-reach [--set k=v ...] > p.toml   # the validated problem as TOML
    ffplan problems --show planar3-reach --json > p.json            # ... as JSON
    ffplan plan p.toml         # both forms are problem files ``ffplan plan`` reads

The list reads the TOML files only (no robot model, no solver stack), so it is quick; ``--show``
loads and validates the problem.
"""
from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

from ffplan import problems as problems_pkg

PROBLEMS_DIR = Path(problems_pkg.__file__).resolve().parent


def add_parser(sub) -> None:
    p = sub.add_parser("problems", help="list the shipped problems",
                       description="List the problems shipped in problems/*.toml (name and a "
                                   "one-line description), or show one validated problem as a "
                                   "problem file (TOML; JSON with --json) that ffplan plan reads.")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--show", metavar="PROBLEM",
                   help="print this problem (name or path) after validation, as TOML (--json: JSON)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override for --show, e.g. goal.ee_position=[1.2,0.4]")
    p.set_defaults(func=run)


def list_entries() -> list[dict]:
    """One entry per shipped problem file, sorted by name: ``{name, description, robot, mode,
    objective}`` read from the TOML (not validated); ``{name, error}`` when it cannot be read."""
    out = []
    for path in sorted(PROBLEMS_DIR.glob("*.toml")):
        try:
            d = tomllib.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            out.append({"name": path.stem, "error": {"code": "INVALID_PROBLEM", "message": str(exc)}})
            continue
        robot = d.get("robot")
        if isinstance(robot, dict):
            robot = Path(str(robot.get("urdf", "?"))).stem
        objective = d.get("objective") if isinstance(d.get("objective"), dict) else {}
        desc = str(d.get("description", "")).strip().splitlines()
        out.append({"name": path.stem, "description": desc[0] if desc else "", "robot": str(robot),
                    "mode": str(d.get("mode", "free-floating")),
                    "objective": str(objective.get("type", "effort"))})
    return out


# --- TOML output --------------------------------------------------------------------------------
def _value(v) -> str:
    """One TOML value (strings as JSON strings: their escapes are TOML's)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items() if x is not None) + "}"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() and k.isascii() else json.dumps(k)


def _table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def to_toml(d: dict) -> str:
    """``d`` (a problem's ``to_dict``) as TOML: scalars first, then one ``[table]`` per
    sub-table (deeper tables inline) and ``[[array]]`` entries for lists of tables; None
    values are left out (TOML has no null, and the loader's defaults apply)."""
    lines, tail = [], []
    for k, v in d.items():
        if v is None:
            continue
        if isinstance(v, dict):
            tail += ["", f"[{_key(k)}]"] + [f"{_key(a)} = {_value(b)}" for a, b in v.items() if b is not None]
        elif _table_array(v):
            for item in v:
                tail += ["", f"[[{_key(k)}]]"] + [f"{_key(a)} = {_value(b)}" for a, b in item.items()
                                                  if b is not None]
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    return "\n".join(lines + tail) + "\n"


def run(args) -> int:
    if args.show:
        # deferred on purpose: validation loads the robot (pinocchio), which the plain list must
        # not pay for (``ffplan problems`` lists in ~0.3 s instead of seconds)
        from ffplan.planner.problem.loading import load_problem, parse_set
        d = load_problem(args.show, parse_set(args.set) or None).to_dict()
        print(json.dumps(d, indent=2) if args.json else to_toml(d), end="\n" if args.json else "")
        return 0
    entries = list_entries()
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
