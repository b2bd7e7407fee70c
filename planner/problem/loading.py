"""Problem sources: the shipped TOML files, paths, inline tables, and overrides.

A problem is given as a shipped name (``problems/<name>.toml``), a path to a TOML
file, an inline table (e.g. from the service) or a :class:`Problem`;
:func:`load_problem` deep-merges the overrides (:func:`deep_merge`; on the command
line :func:`parse_set` turns ``--set key=value`` items into one) and validates
(:func:`ffplan.planner.problem.validation.validate`).

Top-level keys of a problem (a TOML file or the same dict inline)::

    name, description
    robot       = "planar3"              # a shipped robot, or a table {urdf, root, ee_frame}
    mode        = "free-floating"        # | "free-flying"
    [start]     q (n) [rad]; base (3|7, default identity) planar [x, y, theta], spatial [x y z qx qy qz qw]
    [goal]      ee_position (2|3) [m] in W; base_attitude (planar theta [rad] | spatial quaternion xyzw
                | "start" = restore the start attitude); ee_orientation (spatial only, quaternion xyzw)
    [horizon]   duration [s]; intervals N; free_time (bool); max_duration [s]; min_duration [s]
    [objective] type = "effort" | "fuel" | "attitude" | "time"; weights = {effort, fuel, attitude, time, rate}
    [limits]    joint (bool: URDF position limits, default true); rate [rad/s] (scalar or n, default URDF);
                torque [N m] (scalar or n, optional: enforced via the torque constraint);
                piw (bool: PIW radius band constraint, default false)
    [[obstacles]] {type = "sphere", center, radius} | {type = "box", center, half_extents}
                  | {type = "capsule", center, half_axis, radius}   (in W)
    [solver]    time_budget_s, max_iter, tol, seed (RNG seed), initial_guess ("ompl" | "straight"),
                sigma_margin (sigma_min(J*) >= margin), nlpsol ("ipopt"; "fatrop" is refused), warm_start (bool),
                diagnose (bool, default true: an INFEASIBLE fixed-duration plan is re-solved at 3x the
                duration and with a free final time to suggest a duration,
                :mod:`ffplan.planner.planning.diagnosis`)
"""
from __future__ import annotations

import copy
import difflib
import json
import logging
import os
import threading
import tomllib
from pathlib import Path

from ffplan.planner.errors import ProblemError, UnknownProblemError
from ffplan.planner.model.robot import PROBLEMS_DIR
from ffplan.planner.problem.spec import Problem
from ffplan.planner.problem.validation import check_counts, validate

__all__ = ["MAX_TABLE_DEPTH", "list_problems", "read_toml", "load_problem", "deep_merge",
           "copy_table", "parse_set", "parse_value"]

log = logging.getLogger(__name__)

MAX_PARSED = 64          # parsed problem files kept by read_toml
_PARSED: dict = {}       # (path, mtime_ns, size) -> parsed table
_PARSED_LOCK = threading.Lock()
MAX_TABLE_DEPTH = 32     # nesting of tables / lists in a problem or its overrides (as the service's JSON)


# --- the shipped problems and TOML files ------------------------------------------------------
def list_problems() -> list[tuple[str, str]]:
    """The shipped problems: ``[(name, one-line description), ...]`` sorted by name."""
    out = []
    for p in sorted(PROBLEMS_DIR.glob("*.toml")):
        try:
            with open(p, "rb") as f:
                d = tomllib.load(f)
            desc = str(d.get("description", "")).strip().splitlines()
            out.append((p.stem, desc[0] if desc else ""))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            log.warning("cannot read problem file %s: %s", p, exc)
    return out


def read_toml(path: Path) -> dict:
    """A problem file's table (:class:`ProblemError` field ``file`` when unreadable or not TOML).
    A ``.json`` file is read as JSON (the form ``ffplan problems --show --json`` prints).
    Parsed TOML is kept by path, modification time and size (:data:`MAX_PARSED` files; a
    request for a shipped problem then skips the parse) and returned as a copy."""
    return copy.deepcopy(_parsed(path))


def _parsed(path: Path) -> dict:
    """:func:`read_toml`'s table itself, not a copy: a TOML file's is the one kept (callers
    copy it before changing anything, as :func:`deep_merge` does); a JSON file's is new."""
    if Path(path).suffix.lower() == ".json":
        return _read_json(Path(path))
    try:
        st = os.stat(path)
        key = (os.path.abspath(path), st.st_mtime_ns, st.st_size)
        hit = _PARSED.get(key)
        if hit is None:
            with open(path, "rb") as f:
                hit = tomllib.load(f)
            with _PARSED_LOCK:                  # the service loads problems in threads
                while len(_PARSED) >= MAX_PARSED:
                    _PARSED.pop(next(iter(_PARSED)), None)
                _PARSED[key] = hit
        return hit
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"problem file {path} is not valid TOML: {exc}", field="file",
                           value=str(path), allowed="TOML") from exc
    except OSError as exc:
        raise ProblemError(f"cannot read problem file {path}: {exc}", field="file",
                           value=str(path)) from exc


def _read_json(path: Path) -> dict:
    """A problem file in JSON: one object with the keys of a TOML problem."""
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ProblemError(f"problem file {path} is not valid JSON: {exc}", field="file",
                           value=str(path), allowed="JSON object") from exc
    except OSError as exc:
        raise ProblemError(f"cannot read problem file {path}: {exc}", field="file",
                           value=str(path)) from exc
    if not isinstance(raw, dict):
        raise ProblemError(f"problem file {path} is not a JSON object", field="file",
                           value=type(raw).__name__, allowed="JSON object")
    return raw


def _from_file(s: str, p: Path, as_path: bool) -> tuple[dict, str, Path]:
    """``(table, source, base_dir)`` of a problem file given as a path or a shipped name."""
    if as_path:
        if not p.is_file():
            raise UnknownProblemError(f"problem file not found: {s}", field="problem", value=s,
                                      allowed="a problem name or an existing .toml file",
                                      hint=f"known problems: {', '.join(n for n, _ in list_problems())}")
        raw = dict(_parsed(p))          # a shallow copy: load_problem's deep_merge copies the rest
        raw.setdefault("name", p.stem)
        return raw, str(p), p.resolve().parent
    p = PROBLEMS_DIR / f"{s}.toml"
    if not p.is_file():
        names = [n for n, _ in list_problems()]
        close = difflib.get_close_matches(s, names, n=1)
        raise UnknownProblemError(f"unknown problem {s!r}", field="problem", value=s,
                                  allowed=", ".join(names),
                                  hint=f"did you mean {close[0]!r}?" if close else
                                  "or give a path to a .toml file")
    raw = dict(_parsed(p))              # a shallow copy: load_problem's deep_merge copies the rest
    raw.setdefault("name", s)
    return raw, str(p), p.parent


def load_problem(spec, overrides: dict | None = None) -> Problem:
    """Load and validate a problem.

    Args:
        spec: a shipped problem name (``problems/<name>.toml``), a path to a
            TOML file, a dict (inline problem, e.g. from the service) or a
            :class:`Problem` (re-validated from its ``to_dict``).
        overrides: a partial problem deep-merged over the spec (:func:`deep_merge`).

    Raises:
        UnknownProblemError: unknown name (the known ones are listed).
        ProblemError: invalid field (``field`` is the dotted path).
        UnreachableGoalError: the goal lies outside the reachable radius range.
        RobotError: the robot cannot be loaded (unknown name, bad URDF, ...).
    """
    source = base_dir = None
    if isinstance(spec, Problem):
        raw, source = spec.to_dict(), spec.source
    elif isinstance(spec, dict):
        raw = spec                               # deep_merge copies it
    elif isinstance(spec, (str, Path)):
        s = str(spec)
        p = Path(s)
        as_path = (isinstance(spec, Path) or s.endswith((".toml", ".json")) or "/" in s
                   or p.is_file())
        raw, source, base_dir = _from_file(s, p, as_path)
    else:
        raise ProblemError("a problem is a name, a path or a table", field="problem",
                           value=type(spec).__name__, allowed="str | path | dict")
    check_counts(overrides)               # before copying a huge request
    check_counts(raw)
    return validate(deep_merge(raw, overrides), source=source, base_dir=base_dir)


# --- overrides and --set ----------------------------------------------------------------------
def copy_table(v, fld: str = "problem", limit: int = MAX_TABLE_DEPTH, _depth: int = 0):
    """A deep copy of a table of dicts, lists and scalars, several times faster than
    ``copy.deepcopy`` on large requests; :class:`ProblemError` (``field`` = ``fld``) when it
    nests deeper than ``limit`` (the recursion stops there)."""
    if isinstance(v, (dict, list, tuple)) and _depth >= limit:
        raise ProblemError(f"{fld} nests tables or lists deeper than {limit} levels", field=fld,
                           value=f"depth > {limit}", allowed=f"at most {limit} levels")
    if isinstance(v, dict):
        return {k: copy_table(x, fld, limit, _depth + 1) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        out = [copy_table(x, fld, limit, _depth + 1) for x in v]
        return out if isinstance(v, list) else tuple(out)
    if v is None or isinstance(v, (str, int, float, bool)):
        return v
    return copy.deepcopy(v)


def deep_merge(base: dict, overrides: dict | None) -> dict:
    """Recursive merge of ``overrides`` over ``base`` (new dict; inputs untouched).

    Tables merge key by key; any other value (scalars, lists — also the
    ``obstacles`` array) replaces the base value.  Unknown keys are kept and
    rejected later by the validation.  Raises :class:`ProblemError` when the
    overrides are not a table, or either nests deeper than :data:`MAX_TABLE_DEPTH`.
    """
    out = copy_table(base)
    if overrides is None:
        return out
    if not isinstance(overrides, dict):
        raise ProblemError("overrides must be a table (dict)", field="overrides",
                           value=overrides, allowed="a partial problem with the same keys")
    overrides = copy_table(overrides, "overrides")

    def rec(dst, src):
        for k, v in src.items():
            if isinstance(v, dict) and isinstance(dst.get(k), dict):
                rec(dst[k], v)
            else:
                dst[k] = v                       # overrides is a private copy already
    rec(out, overrides)
    return out


def parse_value(text: str):
    """A ``--set`` value: JSON, else a TOML value (``nan``, ``true``, ``'str'``, inline
    tables), else the text itself."""
    try:
        return json.loads(text)
    except (ValueError, RecursionError):
        pass
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        return text


def parse_set(items) -> dict:
    """``["goal.ee_position=[1.2,0.4]", "horizon.intervals=30"]`` -> nested override dict.

    Values are parsed by :func:`parse_value`.  Raises :class:`ProblemError` (field
    ``--set``) for an item without ``=`` or with an empty path component, or when one
    item sets a key inside another item's scalar.
    """
    out: dict = {}
    for item in items or ():
        if not isinstance(item, str) or "=" not in item:
            raise ProblemError("--set needs KEY=VALUE", field="--set", value=item,
                               allowed="dotted.key=value, e.g. goal.ee_position=[1.2,0.4]")
        key, text = item.split("=", 1)
        parts = [p.strip() for p in key.strip().split(".")]
        if not parts or any(not p for p in parts):
            raise ProblemError("--set key has an empty component", field="--set", value=item,
                               allowed="dotted.key=value, e.g. horizon.intervals=30")
        d = out
        for i, p in enumerate(parts[:-1]):
            nxt = d.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ProblemError("--set assigns inside a value that is not a table",
                                   field=".".join(parts[: i + 1]), value=item,
                                   allowed="keys of a table")
            d = nxt
        d[parts[-1]] = parse_value(text.strip())
    return out
