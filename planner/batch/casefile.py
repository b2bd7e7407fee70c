"""Case files: JSON Lines, one case per line.

:func:`read_case_file` reads one; a bad line is reported (line number, error code and reason, a
:class:`LineError`) and does not stop the others.  :func:`write_case_file` writes one atomically.
"""
from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from ffplan.planner.batch.cases import Case, check_case_id, is_problem_path, make_case
from ffplan.planner.errors import FFPlanError, InvalidRequestError
from ffplan.planner.results.plan import write_text_atomic

log = logging.getLogger(__name__)

CASE_SCHEMA = "ffplan/case@1"
LINE_KEYS = ("problem", "overrides", "label", "meta", "timeout_s", "schema", "id")
MAX_LINE_CHARS = 1_000_000


@dataclass
class LineError:
    """A case-file line that could not be turned into a case."""

    path: str
    line: int           # 1-based
    code: str           # error code (INVALID_REQUEST, INVALID_PROBLEM, UNKNOWN_PROBLEM, ...)
    reason: str
    text: str = ""      # the line, shortened

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.code}: {self.reason}"

    def to_dict(self) -> dict:
        return {"path": self.path, "line": self.line, "code": self.code, "reason": self.reason,
                "text": self.text}


def _finite(x) -> bool:
    if isinstance(x, float):
        return math.isfinite(x)
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    if isinstance(x, list):
        return all(_finite(v) for v in x)
    return True


def _reject_constant(name: str):
    raise InvalidRequestError(f"non-finite number {name} in case line", value=name, allowed="finite numbers")


def parse_case_line(text: str, *, base_dir: Path | None = None, source: str = "") -> Case:
    """One JSON Lines record -> :class:`Case`.

    Record: ``{"problem": NAME | PATH | {inline problem}, "overrides"?: {...}, "label"?: str,
    "meta"?: {...}, "timeout_s"?: s, "id"?: str}``.  A relative problem path is looked up next to the case file
    (``base_dir``) first, then in the working directory.  A given ``id`` names the case's output
    files and must match :data:`ffplan.planner.batch.cases.CASE_ID_PATTERN` (the ids ``ffplan cases``
    writes are the computed ones); without one the id is computed from the problem and overrides.

    Raises:
        InvalidRequestError: not JSON, not an object, unknown keys, wrong types, NaN/Infinity,
            a bad id, unreadable problem file.
    """
    if len(text) > MAX_LINE_CHARS:
        raise InvalidRequestError("line too long", value=len(text), allowed=f"<= {MAX_LINE_CHARS} characters")
    try:
        d = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise InvalidRequestError(f"not JSON: {exc}") from exc
    except RecursionError as exc:
        raise InvalidRequestError("case line nested too deeply", allowed="a flat case object") from exc
    if not isinstance(d, dict):
        raise InvalidRequestError("a case line must be a JSON object", value=type(d).__name__,
                                  allowed='{"problem": ..., "overrides": {...}}')
    unknown = sorted(set(d) - set(LINE_KEYS))
    if unknown:
        raise InvalidRequestError(f"unknown key {unknown[0]!r} in case line", field=unknown[0],
                                  allowed=", ".join(LINE_KEYS))
    if "problem" not in d:
        raise InvalidRequestError("case line has no problem", field="problem",
                                  allowed="a problem name, a problem file path or an inline problem object")
    prob = d["problem"]
    if isinstance(prob, str):
        if not prob.strip():
            raise InvalidRequestError("empty problem", field="problem", value=prob)
        if is_problem_path(prob) and not Path(prob).is_absolute():
            cands = ([base_dir / prob] if base_dir is not None else []) + [Path(prob)]
            found = next((c for c in cands if c.is_file()), None)
            if found is None:
                raise InvalidRequestError(f"problem file not found: {prob}", field="problem", value=prob,
                                          allowed="a path relative to the case file or the working directory")
            prob = str(found.resolve())
    elif not isinstance(prob, dict):
        raise InvalidRequestError("problem must be a string or an object", field="problem",
                                  value=type(prob).__name__, allowed="name | path | {inline problem}")
    over = d.get("overrides", {})
    if over is None:
        over = {}
    if not isinstance(over, dict):
        raise InvalidRequestError("overrides must be an object", field="overrides", value=type(over).__name__,
                                  allowed='{"goal": {"ee_position": [x, y]}, ...}')
    if not _finite(over) or (isinstance(prob, dict) and not _finite(prob)):
        raise InvalidRequestError("non-finite number in case line", field="overrides", allowed="finite numbers")
    label = d.get("label")
    if label is not None and not isinstance(label, str):
        raise InvalidRequestError("label must be a string", field="label", value=label)
    meta = d.get("meta") or {}
    if not isinstance(meta, dict):
        raise InvalidRequestError("meta must be an object", field="meta", value=type(meta).__name__)
    return make_case(prob, over, source=source, label=label, meta=meta, timeout_s=d.get("timeout_s"),
                     id=check_case_id(d["id"]) if "id" in d else None)


def read_case_file(path: str | Path, validate: Callable[[Case], None] | None = None
                   ) -> tuple[list[Case], list[LineError]]:
    """Read a JSON Lines case file; bad lines are collected, the rest are returned.

    Blank lines and lines starting with ``#`` are skipped.  ``validate(case)`` (e.g. loading the
    problem with its overrides) may raise :class:`~ffplan.planner.errors.FFPlanError`; such a line becomes a
    :class:`LineError` too.

    Raises:
        InvalidRequestError: the file itself cannot be read.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InvalidRequestError(f"cannot read case file {p}: {exc.strerror}", field="input", value=str(p)) from exc
    cases: list[Case] = []
    errors: list[LineError] = []
    for i, bline in enumerate(raw.split(b"\n"), start=1):
        try:
            text = bline.decode("utf-8")
        except UnicodeDecodeError as exc:
            errors.append(LineError(str(p), i, "INVALID_REQUEST", f"not UTF-8: {exc.reason} at byte {exc.start}",
                                    repr(bline[:80])))
            continue
        s = text.strip()
        if not s or s.startswith("#"):
            continue
        short = s if len(s) <= 120 else s[:117] + "..."
        try:
            case = parse_case_line(s, base_dir=p.resolve().parent, source=f"{p.name}:{i}")
            if validate is not None:
                validate(case)
        except FFPlanError as exc:
            errors.append(LineError(str(p), i, exc.code, str(exc), short))
            continue
        cases.append(case)
    for e in errors:
        log.debug("%s", e)
    return cases, errors


def write_case_file(path: str | Path | None, cases: Iterable[Case]) -> str:
    """The JSON Lines text of ``cases``; written atomically to ``path`` when given."""
    text = "".join(json.dumps(c.to_line(), allow_nan=False) + "\n" for c in cases)
    if path is not None:
        write_text_atomic(path, text)
    return text
