"""Typed readers of problem-table fields: each returns the value or raises a
:class:`~ffplan.planner.errors.ProblemError` naming the dotted field path, the value and what
is allowed (with a "did you mean" hint for near-miss keys and choices).
"""
from __future__ import annotations

import difflib
import math

import numpy as np

from ffplan.planner.errors import ProblemError

__all__ = ["MAX_ABS_NUMBER", "unknown_key", "check_keys", "table", "is_number", "range_text", "number", "integer", "boolean",
           "string", "vector", "scalar_or_vector", "unit_quaternion"]

QUAT_NORM_TOL = 1e-3     # |q| may differ from 1 by this before it is rejected (then normalised)
MAX_ABS_NUMBER = 1e12    # no number of a problem is larger in magnitude (positions, angles, weights, ...)


def unknown_key(key: str, path: str, allowed) -> ProblemError:
    """The error for key ``path + key`` not in ``allowed`` (hint: the closest allowed key)."""
    allowed = list(allowed)
    close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.5)
    hint = f"did you mean {(path + close[0])!r}?" if close else None
    return ProblemError(f"unknown key {path + key!r}", field=path + key, value=key,
                        allowed=", ".join(allowed), hint=hint)


def check_keys(d: dict, allowed, path: str) -> None:
    """Raise for the first key of ``d`` not in ``allowed`` (``path`` prefixes the field)."""
    for k in d:
        if k not in allowed:
            raise unknown_key(str(k), path, allowed)


def table(raw: dict, key: str, required: bool = False) -> dict:
    """``raw[key]`` as a table; ``{}`` when absent and not ``required``."""
    if key not in raw:
        if required:
            raise ProblemError(f"missing table [{key}]", field=key, allowed="a table")
        return {}
    v = raw[key]
    if not isinstance(v, dict):
        raise ProblemError(f"{key} must be a table", field=key, value=v, allowed="a table")
    return v


def is_number(v) -> bool:
    """An int or float that is not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def range_text(lo: float | None, hi: float | None, unit: str = "") -> str:
    """``"[lo, hi] unit"`` (an open side as ``>=`` / ``<=``): the ``allowed`` of a range error."""
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f"[{lo:g}, {hi:g}]{u}"
    return f">= {lo:g}{u}" if lo is not None else f"<= {hi:g}{u}"


def number(v, fld: str, *, positive=False, nonneg=False, allowed=None, lo: float | None = None,
           hi: float | None = None, unit: str = "") -> float:
    """A finite float of magnitude at most :data:`MAX_ABS_NUMBER` (optionally > 0 or >= 0, and
    inside ``[lo, hi]``; ``unit`` names the unit in the range error)."""
    if not is_number(v):
        raise ProblemError(f"{fld} must be a number", field=fld, value=v,
                           allowed=allowed or "a finite number")
    try:
        x = float(v)
    except OverflowError:                  # an int beyond the float range
        x = math.inf
    if not math.isfinite(x):
        raise ProblemError(f"{fld} must be finite", field=fld, value=v,
                           allowed=allowed or "a finite number")
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise ProblemError(f"{fld} is out of range", field=fld, value=v,
                           allowed=range_text(lo, hi, unit))
    if abs(x) > MAX_ABS_NUMBER:
        raise ProblemError(f"{fld} is too large in magnitude", field=fld, value=v,
                           allowed=allowed or f"|{fld}| <= {MAX_ABS_NUMBER:g}")
    if positive and not x > 0:
        raise ProblemError(f"{fld} must be positive", field=fld, value=v, allowed=allowed or "> 0")
    if nonneg and x < 0:
        raise ProblemError(f"{fld} must be non-negative", field=fld, value=v,
                           allowed=allowed or ">= 0")
    return x


def integer(v, fld: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """An int (not a bool), optionally >= ``minimum`` and <= ``maximum``."""
    allowed = ("an integer in " + range_text(minimum, maximum)
               if minimum is not None or maximum is not None else "an integer")
    if not isinstance(v, int) or isinstance(v, bool):
        raise ProblemError(f"{fld} must be an integer", field=fld, value=v, allowed=allowed)
    if minimum is not None and v < minimum:
        raise ProblemError(f"{fld} must be >= {minimum}", field=fld, value=v, allowed=allowed)
    if maximum is not None and v > maximum:
        raise ProblemError(f"{fld} must be <= {maximum}", field=fld, value=v, allowed=allowed)
    return int(v)


def boolean(v, fld: str) -> bool:
    """A bool (no truthy strings or numbers)."""
    if not isinstance(v, bool):
        raise ProblemError(f"{fld} must be true or false", field=fld, value=v, allowed="true | false")
    return v


def string(v, fld: str, choices=None) -> str:
    """A string, optionally one of ``choices``."""
    if not isinstance(v, str):
        raise ProblemError(f"{fld} must be a string", field=fld, value=v,
                           allowed=" | ".join(choices) if choices else "a string")
    if choices is not None and v not in choices:
        close = difflib.get_close_matches(v, list(choices), n=1)
        raise ProblemError(f"{fld} {v!r} is not one of {', '.join(choices)}", field=fld, value=v,
                           allowed=" | ".join(choices),
                           hint=f"did you mean {close[0]!r}?" if close else None)
    return v


def vector(v, fld: str, lengths, *, positive=False, what="") -> np.ndarray:
    """A list of finite numbers of one of ``lengths`` (an int or a tuple). Shape (len,)."""
    lengths = (lengths,) if isinstance(lengths, int) else tuple(lengths)
    allowed = f"a list of {' or '.join(map(str, lengths))} finite numbers{what}"
    if not isinstance(v, (list, tuple)):
        raise ProblemError(f"{fld} must be a list", field=fld, value=v, allowed=allowed)
    if len(v) not in lengths:
        raise ProblemError(f"{fld} has length {len(v)}", field=fld, value=v, allowed=allowed)
    out = [number(x, f"{fld}[{i}]", positive=positive, allowed=allowed) for i, x in enumerate(v)]
    return np.array(out, dtype=float)


def scalar_or_vector(v, fld: str, n: int) -> np.ndarray:
    """A positive number (repeated n times) or a list of n positive numbers. Shape (n,)."""
    if is_number(v):
        return np.full(n, number(v, fld, positive=True, allowed=f"a number > 0 or a list of {n}"))
    return vector(v, fld, n, positive=True, what=" > 0")


def unit_quaternion(v, fld: str) -> np.ndarray:
    """A quaternion xyzw of norm 1 within :data:`QUAT_NORM_TOL`, returned normalised. Shape (4,)."""
    qv = vector(v, fld, 4, what=" (quaternion x y z w)")
    nrm = float(np.linalg.norm(qv))
    if abs(nrm - 1.0) > QUAT_NORM_TOL:
        raise ProblemError(f"{fld} is not a unit quaternion (norm {nrm:.6g})", field=fld,
                           value=list(v), allowed="a unit quaternion [x, y, z, w]",
                           hint="normalise it")
    return qv / nrm
