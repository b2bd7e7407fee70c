"""Case sets for batch planning: a problem plus overrides, with a stable id.

A *case* is one planning request: a problem (a name in ``problems/``, a path
to a problem file, or an inline problem dict) and a partial problem of
overrides deep-merged over it (``{"goal": {"ee_position": [1.2, 0.4]}}``).

* :func:`random_cases` samples goals the robot can reach: random joint angles
  inside the joint limits, forward kinematics, and — for a free-floating
  robot — the Virtual-Manipulator relation with the system centre of mass
  (CM) fixed at its start value ``c0`` (DESIGN §2, eqs. 1–5):
  ``p_E = c0 + R_base (p_E(q) - c(q))`` with the base attitude at its start
  value, so the goal is reachable with the base attitude restored (the
  constrained-attitude workspace, a subset of the free-floating reachable
  set).  A free-flying robot holds its base: ``p_E = FK(base0, q)``.
  ``in_piw=True`` keeps only goals inside the Path-Independent Workspace
  (:mod:`ffplan.planner.analysis.singularity`).
* :func:`grid_cases` is the cartesian product of values of dotted override
  keys (``goal.ee_position``).
* :func:`read_case_file` reads JSON Lines, one case per line; a bad line is
  reported (line number and reason) and does not stop the others.

The case id is ``<slug>-<12 hex>``: the slug names the problem, the hex is a
SHA-256 of the problem's identity and the canonical JSON of the overrides
(numbers as floats, keys sorted), so the same case always maps to the same
output files and reruns of a batch resume where they stopped.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

from ffplan.planner.errors import FFPlanError, InvalidRequestError, ProblemError

log = logging.getLogger(__name__)

CASE_SCHEMA = "ffplan/case@1"
LINE_KEYS = ("problem", "overrides", "label", "meta", "timeout_s", "schema", "id")
PROBLEM_SUFFIXES = (".toml",)
GOAL_KEY = "goal.ee_position"
MAX_LINE_CHARS = 1_000_000
_SLUG_RE = re.compile(r"[^A-Za-z0-9_.-]+")


# --------------------------------------------------------------------------------------------------
# the case and its id
# --------------------------------------------------------------------------------------------------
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

    def request(self) -> dict:
        """The pickle/JSON-safe request a worker or the service receives."""
        return {"id": self.id, "problem": self.problem, "overrides": self.overrides,
                "source": self.source, "label": self.label, "timeout_s": self.timeout_s}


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
    try:                                   # numpy scalars / arrays
        import numpy as np
        if isinstance(x, np.ndarray):
            return _canonical(x.tolist())
        if isinstance(x, np.generic):
            return _canonical(x.item())
    except ImportError:                    # pragma: no cover
        pass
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
    """Deep merge (``over`` wins); uses :func:`ffplan.planner.problem.problem.deep_merge` when it exists."""
    try:
        from ffplan.planner.problem.problem import deep_merge
    except ImportError:
        deep_merge = None
    if deep_merge is not None:
        return deep_merge(base, over)
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(out.get(k), dict) and isinstance(v, dict) else v
    return out


# --------------------------------------------------------------------------------------------------
# JSON Lines
# --------------------------------------------------------------------------------------------------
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
    (``base_dir``) first, then in the working directory.  A given ``id`` must equal the id computed
    from the problem and overrides (it is there so a reader can see which files belong to a line).

    Raises:
        InvalidRequestError: not JSON, not an object, unknown keys, wrong types, NaN/Infinity,
            id mismatch, unreadable problem file.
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
    case = make_case(prob, over, source=source, label=label, meta=meta, timeout_s=d.get("timeout_s"))
    if "id" in d and d["id"] != case.id:
        raise InvalidRequestError("case id does not match its problem and overrides", field="id",
                                  value=d["id"], allowed=case.id,
                                  hint="drop the id (it is computed) or regenerate the case file")
    return case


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
        from ffplan.planner.batch.batch import write_text_atomic
        write_text_atomic(path, text)
    return text


# --------------------------------------------------------------------------------------------------
# generators
# --------------------------------------------------------------------------------------------------
def _load_problem(problem, overrides=None):
    from ffplan.planner.problem.problem import load_problem  # late: the planner package may import this module
    return load_problem(problem, overrides)


def grid_cases(problem, key: str | list[str], values, *, base_overrides: dict | None = None,
               validate: bool = True) -> list[Case]:
    """Cases over a grid of override values.

    Args:
        problem: problem name, path or inline dict.
        key: dotted override key (``"goal.ee_position"``) or a list of keys.
        values: list of values for one key, or (with a list of keys) one list of values per key;
            the cases are their cartesian product, first key slowest.
        base_overrides: merged under every grid point.
        validate: load each case's problem (typed error naming the key and value when invalid).

    Raises:
        InvalidRequestError: keys/values of the wrong shape; ProblemError (and subclasses) from
            :func:`ffplan.planner.problem.problem.load_problem` when ``validate``.
    """
    keys = [key] if isinstance(key, str) else list(key)
    vals = [values] if isinstance(key, str) else list(values)
    if not keys or len(keys) != len(vals):
        raise InvalidRequestError("one list of values per key", field="values", value=len(vals),
                                  allowed=f"{len(keys)} lists")
    for k, v in zip(keys, vals):
        if not isinstance(v, (list, tuple)) or len(v) == 0:
            raise InvalidRequestError(f"values for {k} must be a non-empty JSON list", field="values",
                                      value=v, allowed="[v1, v2, ...]")
    if isinstance(problem, str) and is_problem_path(problem):
        problem = str(Path(problem).resolve())
    cases = []
    for combo in itertools.product(*vals):
        over = dict(base_overrides or {})
        for k, v in zip(keys, combo):
            over = merge(over, nested(k, v))
        if validate:
            try:
                _load_problem(problem, over)
            except ProblemError as exc:
                raise type(exc)(f"grid value {list(combo)!r} is invalid: {exc.message}", field=exc.field,
                                value=exc.value, allowed=exc.allowed, hint=exc.hint) from exc
        cases.append(make_case(problem, over, source=f"grid:{len(cases) + 1}"))
    return cases


def _problem_start(prob):
    """``(robot, base0, q0, mode)`` of a loaded :class:`ffplan.planner.problem.problem.Problem`."""
    import numpy as np
    robot = prob.robot_model()
    return robot, np.asarray(prob.start.base, dtype=float), np.asarray(prob.start.q, dtype=float), prob.mode


def reachable_goal(robot, base0, q0, q, mode: str = "free-floating"):
    """End-effector position in W [m] reached at joint angles ``q`` with the base attitude of ``base0``.

    Free-floating: the CM stays at ``c0 = com(base0, q0)`` (zero momentum) and, by the
    Virtual-Manipulator relation, ``p_E = c0 + R(base0) (p_E(q) - c(q))`` — computed as
    ``FK(base0, q) - com(base0, q) + c0``.  Free-flying: ``FK(base0, q)``.  Shape (2,) or (3,).
    """
    if mode == "free-flying":
        return robot.ee_position(base0, q)
    d = robot.ee_dim
    c0 = robot.com(base0, q0)[:d]
    return robot.ee_position(base0, q) - robot.com(base0, q)[:d] + c0


def _piw_test(robot, base0, q0, joint_limits: bool = True):
    """A function ``point -> bool``: is the W point in the planning PIW about the start CM
    (:func:`ffplan.planner.analysis.singularity.planning_piw`, the one the seeds and the OCP use; joint range of
    the problem's ``limits.joint``)."""
    from ffplan.planner.analysis.singularity import planning_piw
    ws = planning_piw(robot, joint_limits)
    c0 = robot.com(base0, q0)
    return lambda p: bool(ws.in_piw(p, com=c0))


def random_cases(problem, n: int, seed: int, in_piw: bool = False, *, margin: float = 0.1,
                 min_distance: float = 0.05, max_tries: int = 200) -> list[Case]:
    """``n`` cases with random reachable end-effector goals (override ``goal.ee_position``).

    Joint angles are drawn uniformly inside the limits shrunk by ``margin`` [rad]
    (``np.random.default_rng(seed)``); the goal is :func:`reachable_goal`.  Goals closer than
    ``min_distance`` [m] to the start end effector are redrawn; with ``in_piw`` so are goals outside
    the PIW.  The sampled joint angles and radius about the CM are kept in ``case.meta``.

    Raises:
        InvalidRequestError: ``n < 1``, or fewer than ``n`` goals found in ``max_tries * n`` draws.
        ProblemError / UnknownProblemError: from loading the problem.
    """
    import numpy as np
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise InvalidRequestError("number of cases must be a positive integer", field="n", value=n, allowed=">= 1")
    if isinstance(problem, str) and is_problem_path(problem):
        problem = str(Path(problem).resolve())
    prob = _load_problem(problem)
    robot, base0, q0, mode = _problem_start(prob)
    rng = np.random.default_rng(seed)
    test = _piw_test(robot, base0, q0, prob.limits.joint) if in_piw else None
    d = robot.ee_dim
    c0 = robot.com(base0, q0)[:d]
    p_start = robot.ee_position(base0, q0)
    cases: list[Case] = []
    tries = 0
    while len(cases) < n:
        tries += 1
        if tries > max_tries * n:
            raise InvalidRequestError(f"found only {len(cases)} of {n} reachable goals in {tries - 1} draws",
                                      field="n", value=n, hint="drop --in-piw or ask for fewer cases")
        q = robot.random_q(rng, margin)
        p = reachable_goal(robot, base0, q0, q, mode)
        if np.linalg.norm(p - p_start) < min_distance:
            continue
        if test is not None and not test(p):
            continue
        goal = [round(float(x), 12) for x in p]
        meta = {"generator": "random", "seed": seed, "index": len(cases), "q_sample": [float(x) for x in q],
                "radius_m": float(np.linalg.norm(p - c0)), "in_piw": bool(in_piw)}
        cases.append(make_case(problem, nested(GOAL_KEY, goal), source=f"random:{len(cases) + 1}", meta=meta))
    log.info("random_cases: %d goals in %d draws (seed %d, in_piw %s)", n, tries, seed, in_piw)
    return cases
