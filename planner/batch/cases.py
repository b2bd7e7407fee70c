"""The case of a batch: a problem plus overrides, with a stable id.

A *case* is one planning request: a problem (a name in ``problems/``, a path
to a problem file, or an inline problem dict) and a partial problem of
overrides deep-merged over it (``{"goal": {"ee_position": [1.2, 0.4]}}``).
Case files (JSON Lines) are :mod:`ffplan.planner.batch.casefile`; generated case sets
(random reachable goals, grids) are :mod:`ffplan.planner.batch.generate`.

The case id is ``<slug>-<12 hex>``: the slug names the problem, the hex is a
SHA-256 of the problem's identity and the canonical JSON of the overrides
(numbers as floats, keys sorted), so the same case always maps to the same
output files and reruns of a batch resume where they stopped.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.problem.loading import deep_merge

PROBLEM_SUFFIXES = (".toml",)
_SLUG_RE = re.compile(r"[^A-Za-z0-9_.-]+")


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
    """

    problem: Any
    overrides: dict
    id: str
    source: str = ""
    label: str | None = None
    meta: dict = field(default_factory=dict, compare=False)
    timeout_s: float | None = None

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
    slug = _SLUG_RE.sub("_", name).strip("._") or "problem"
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


def make_case(problem, overrides: dict | None = None, *, source: str = "", label: str | None = None,
              meta: dict | None = None, timeout_s: float | None = None) -> Case:
    """A :class:`Case` with its id computed (problem paths made absolute).

    Raises:
        InvalidRequestError: ``timeout_s`` not a finite number > 0.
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
    return Case(problem=problem, overrides=overrides, id=case_id(problem, overrides), source=source,
                label=label, meta=dict(meta or {}), timeout_s=timeout_s)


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
