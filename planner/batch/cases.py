"""The case of a batch: a problem plus overrides, with a stable id.

A *case* is one planning request: a problem (a name in ``problems/``, a path
to a problem file, or an inline problem dict) and a partial problem of
overrides deep-merged over it (``{"goal": {"ee_position": [1.2, 0.4]}}``).
Case files (JSON Lines) are :mod:`ffplan.planner.batch.casefile`; generated case sets
(random reachable goals, grids) are :mod:`ffplan.planner.batch.generate`.

The case id names the case's output files.  A case file may give one (``"id": "reach-01"``):
it must match :data:`CASE_ID_PATTERN` (a letter or digit, then up to 99 letters, digits, ``_``,
``.`` or ``-``; no path separators, no leading dot) and be unique within a batch's input
(:func:`unique_cases`).  Otherwise the id is computed, ``<slug>-<12 hex>``: the slug names the
problem, the hex is a SHA-256 of the problem's identity and the canonical JSON of the case's own
overrides (numbers as floats, keys sorted), so the same case always maps to the same output files
and reruns of a batch resume where they stopped.  The overrides a batch applies to every case
(``ffplan batch --set``, :func:`with_settings`) are batch settings, recorded in the output folder
(:mod:`ffplan.planner.batch.settings`), and do not change the id.  :attr:`Case.key` is the
computed id of everything planned (problem and all overrides): resume checks compare it with
the files on disk, so a file made for other content under the same id is not taken as done.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.problem.loading import deep_merge

PROBLEM_SUFFIXES = (".toml",)
_SLUG_RE = re.compile(r"[^A-Za-z0-9_.-]+")
CASE_ID_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}"
CASE_ID_ALLOWED = "1-100 characters: a letter or digit, then letters, digits, '_', '.' or '-'"
_CASE_ID_RE = re.compile(CASE_ID_PATTERN)


@dataclass(frozen=True)
class Case:
    """One planning request of a batch.

    Attributes:
        problem: a problem name, an absolute path to a problem file, or an inline problem dict.
        overrides: partial problem deep-merged over ``problem`` (may be empty).
        id: stable id ``<slug>-<12 hex>`` (:func:`case_id`); names the output files.
        source: where the case came from (``"cases.jsonl:7"``, ``"argv:2"``).
        label: optional free text carried to the summary.
        meta: optional data carried along (e.g. the sampled joint angles of :func:`random_cases`).
        timeout_s: this case's time budget [s] (None: the batch's ``--timeout``); not part of the id.
        key: :func:`case_id` of the problem and all of ``overrides`` (what is planned); "" unknown.
        custom_id: True when ``id`` was given by the user and differs from the computed one.
    """

    problem: Any
    overrides: dict
    id: str
    source: str = ""
    label: str | None = None
    meta: dict = field(default_factory=dict, compare=False)
    timeout_s: float | None = None
    key: str = field(default="", compare=False)
    custom_id: bool = field(default=False, compare=False)

    @property
    def problem_name(self) -> str:
        """A short name of the problem for tables (name, file stem, or the inline problem's name)."""
        return problem_slug(self.problem)

    def to_line(self) -> dict:
        """The JSON Lines record of this case (see :func:`read_case_file`)."""
        d = {"problem": self.problem, "overrides": self.overrides, "id": self.id}
        if self.label is not None:
            d["label"] = self.label
        if self.meta:
            d["meta"] = self.meta
        if self.timeout_s is not None:
            d["timeout_s"] = self.timeout_s
        return d


def _canonical(x):
    """Canonical JSON-able copy: ints as floats (``1`` and ``1.0`` are the same goal), keys sorted."""
    if isinstance(x, dict):
        return {str(k): _canonical(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (list, tuple)):
        return [_canonical(v) for v in x]
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return x
    if isinstance(x, (int, float)):
        return float(x)
    if isinstance(x, np.ndarray):
        return _canonical(x.tolist())
    if isinstance(x, np.generic):
        return _canonical(x.item())
    return str(x)


def canonical_json(x) -> str:
    """Deterministic compact JSON of ``x`` (see :func:`_canonical`)."""
    return json.dumps(_canonical(x), sort_keys=True, separators=(",", ":"), allow_nan=False)


def is_problem_path(s: str) -> bool:
    """True when ``s`` looks like a problem file path rather than a problem name."""
    return s.endswith(PROBLEM_SUFFIXES) or "/" in s or "\\" in s


def problem_slug(problem) -> str:
    """File-name-safe short name of a problem spec."""
    if isinstance(problem, dict):
        name = problem.get("name") if isinstance(problem.get("name"), str) else "inline"
    else:
        s = str(problem)
        name = Path(s).stem if is_problem_path(s) else s
    slug = _SLUG_RE.sub("_", name).strip("._-") or "problem"
    return slug[:60]


def problem_identity(problem) -> str:
    """What the case id hashes for the problem: its name, a file's content hash, or the inline JSON.

    Raises:
        InvalidRequestError: a problem file that cannot be read.
    """
    if isinstance(problem, dict):
        return "inline:" + canonical_json(problem)
    s = str(problem)
    if is_problem_path(s):
        p = Path(s)
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise InvalidRequestError(f"cannot read problem file {s}: {exc.strerror}", field="problem",
                                      value=s, allowed="an existing problem file or a problem name") from exc
        return "file:" + hashlib.sha256(data).hexdigest()
    return "name:" + s


def case_id(problem, overrides: dict | None = None) -> str:
    """Stable id of a case: ``<slug>-<first 12 hex of sha256(problem identity + overrides)>``."""
    blob = json.dumps({"problem": problem_identity(problem), "overrides": _canonical(overrides or {})},
                      sort_keys=True, separators=(",", ":"), allow_nan=False)
    return f"{problem_slug(problem)}-{hashlib.sha256(blob.encode()).hexdigest()[:12]}"


def check_case_id(value) -> str:
    """``value`` when it is a valid user-given case id (:data:`CASE_ID_PATTERN`).

    Raises:
        InvalidRequestError: not a string or not matching the pattern (field ``id``).
    """
    if not isinstance(value, str) or not _CASE_ID_RE.fullmatch(value):
        raise InvalidRequestError("bad case id", field="id", value=value, allowed=CASE_ID_ALLOWED)
    return value


def make_case(problem, overrides: dict | None = None, *, source: str = "", label: str | None = None,
              meta: dict | None = None, timeout_s: float | None = None, id: str | None = None) -> Case:
    """A :class:`Case` (problem paths made absolute) with the given ``id`` or the computed one.

    Raises:
        InvalidRequestError: ``timeout_s`` not a finite number > 0; ``id`` not matching
            :data:`CASE_ID_PATTERN`.
    """
    if isinstance(problem, str) and is_problem_path(problem):
        problem = str(Path(problem).resolve())
    if timeout_s is not None:
        if isinstance(timeout_s, bool) or not isinstance(timeout_s, (int, float)) or not math.isfinite(timeout_s) \
                or timeout_s <= 0:
            raise InvalidRequestError("timeout_s must be a number > 0", field="timeout_s", value=timeout_s,
                                      allowed="> 0 [s]")
        timeout_s = float(timeout_s)
    overrides = dict(overrides or {})
    key = case_id(problem, overrides)
    cid = key if id is None else check_case_id(id)
    return Case(problem=problem, overrides=overrides, id=cid, source=source, label=label, meta=dict(meta or {}),
                timeout_s=timeout_s, key=key, custom_id=cid != key)


def with_settings(case: Case, set_overrides: dict | None) -> Case:
    """``case`` with a batch's overrides deep-merged over its own (they win); id unchanged, key updated."""
    if not set_overrides:
        return case
    over = merge(case.overrides, set_overrides)
    return replace(case, overrides=over, key=case_id(case.problem, over))


def unique_cases(cases: list[Case]) -> list[Case]:
    """``cases`` with repeats of the same computed id (identical cases) dropped, in input order.

    Raises:
        InvalidRequestError: an id given twice where either is user-given (``custom_id``) or their
            content differs (field ``id``; the message names both sources).
    """
    seen: dict[str, Case] = {}
    for c in cases:
        first = seen.get(c.id)
        if first is None:
            seen[c.id] = c
        elif first.custom_id or c.custom_id or (first.key and c.key and first.key != c.key):
            raise InvalidRequestError(f"case id {c.id!r} is given twice: {first.source or 'case 1'} and "
                                      f"{c.source or 'a later case'}", field="id", value=c.id,
                                      allowed="ids unique within the input", hint="rename one of them")
    return list(seen.values())


def nested(key: str, value) -> dict:
    """``nested("goal.ee_position", v) == {"goal": {"ee_position": v}}``.

    Raises:
        InvalidRequestError: an empty key or an empty part (``"goal..x"``).
    """
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise InvalidRequestError("bad override key", field="key", value=key,
                                  allowed="dotted problem keys such as goal.ee_position")
    d: Any = value
    for p in reversed(parts):
        d = {p: d}
    return d


def merge(base: dict, over: dict) -> dict:
    """Deep merge (``over`` wins; new dict): :func:`ffplan.planner.problem.loading.deep_merge`."""
    return deep_merge(base, over)
