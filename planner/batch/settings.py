"""The settings a batch folder was planned with: ``DIR/batch-settings.json``.

A batch records what decides its answers besides the cases themselves (schema
``ffplan/batch-settings@1``)::

    ffplan_version   the planner's version
    solver           the solve function ("module:function")
    timeout_s        the batch's time budget per case [s] (``--timeout``; None: the problem's)
    warm_start       whether a case may start from a plan its worker solved before
    set              the overrides merged over every case (``--set``), canonical JSON
    problems         problem file (absolute path) -> "sha256:<hex>" of its content

A rerun whose settings differ in any of :data:`COMPARED` is refused (:func:`check_settings`
raises :class:`~ffplan.planner.errors.InvalidRequestError`, field ``settings``, naming each
difference) unless forced; a forced rerun plans every case again and records the new settings.
Problem files are compared where both runs use them (a rerun may add problems).  ``remote`` and
``workers`` are recorded for people (``info``) and not compared.
"""
from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

from ffplan import __version__
from ffplan.planner.batch.cases import Case, canonical_json, is_problem_path
from ffplan.planner.batch.store import ERROR_SUFFIX, PLAN_SUFFIX
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import PROBLEMS_DIR
from ffplan.planner.results.plan import write_json_atomic

log = logging.getLogger(__name__)

SETTINGS_SCHEMA = "ffplan/batch-settings@1"
SETTINGS_NAME = "batch-settings.json"
COMPARED = ("ffplan_version", "solver", "timeout_s", "warm_start", "set")
FORCE_HINT = ("rerun with --force to plan every case again with these settings (their files are replaced), "
              "or choose another --out")


def settings_path(out: Path) -> Path:
    """``DIR/batch-settings.json``."""
    return Path(out) / SETTINGS_NAME


def problem_files(cases: list[Case]) -> dict[str, str]:
    """``{absolute path: "sha256:<hex>"}`` of the problem files the cases use (shipped names too).

    Raises:
        InvalidRequestError: a problem file that cannot be read (field ``problem``).
    """
    out: dict[str, str] = {}
    for c in cases:
        p = c.problem
        if isinstance(p, str) and not is_problem_path(p) and (PROBLEMS_DIR / f"{p}.toml").is_file():
            p = str(PROBLEMS_DIR / f"{p}.toml")      # a shipped name: its file's content counts too
        if isinstance(p, str) and is_problem_path(p) and p not in out:
            try:
                out[p] = "sha256:" + hashlib.sha256(Path(p).read_bytes()).hexdigest()
            except OSError as exc:
                raise InvalidRequestError(f"cannot read problem file {p}: {exc.strerror}", field="problem",
                                          value=p) from exc
    return out


def make_settings(cases: list[Case], *, solver: str, timeout_s: float | None, warm_start: bool,
                  set_overrides: dict | None, info: dict | None = None) -> dict:
    """The settings record of a batch of ``cases`` (see the module docstring)."""
    return {"schema": SETTINGS_SCHEMA, "ffplan_version": __version__, "solver": solver,
            "timeout_s": None if timeout_s is None else float(timeout_s), "warm_start": bool(warm_start),
            "set": json.loads(canonical_json(set_overrides or {})), "problems": problem_files(cases),
            "info": dict(info or {})}


def _show(v) -> str:
    return json.dumps(v, sort_keys=True, separators=(",", ":"))


def _show_at(d: dict, k: str) -> str:
    return _show(d[k]) if k in d else "unset"


def _flat(d, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (non-dict values are leaves)."""
    if not isinstance(d, dict) or (prefix and not d):
        return {prefix: d}
    out: dict = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def _set_differences(old, new) -> list[str]:
    """``set: KEY: OLD -> NEW`` per dotted override key that differs (``unset`` when absent)."""
    a, b = _flat(old or {}), _flat(new or {})
    a.pop("", None)
    b.pop("", None)
    return [f"set: {k}: {_show_at(a, k)} -> {_show_at(b, k)}" for k in sorted(set(a) | set(b))
            if k not in a or k not in b or canonical_json(a[k]) != canonical_json(b[k])]


def differences(old: dict, new: dict) -> list[str]:
    """What differs between two settings records, one phrase per difference (empty: the same)."""
    diffs: list[str] = []
    for k in COMPARED:
        if canonical_json(old.get(k)) == canonical_json(new.get(k)):
            continue
        diffs += (_set_differences(old.get(k), new.get(k)) if k == "set" else
                  [f"{k}: {_show(old.get(k))} -> {_show(new.get(k))}"])
    oldp = old.get("problems") if isinstance(old.get("problems"), dict) else {}
    for path, digest in sorted((new.get("problems") or {}).items()):
        if path in oldp and oldp[path] != digest:
            diffs.append(f"problem file {path}: content changed ({str(oldp[path])[:19]} -> {digest[:19]})")
    return diffs


def read_settings(out: Path) -> dict | None:
    """The settings record of ``out`` (None when there is none).

    Raises:
        InvalidRequestError: the file is there but is not a settings record (field ``settings``).
    """
    p = settings_path(out)
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise InvalidRequestError(f"cannot read the batch settings {p}: {exc}", field="settings", value=str(p),
                                  hint=FORCE_HINT) from exc
    if not isinstance(d, dict) or d.get("schema") != SETTINGS_SCHEMA:
        raise InvalidRequestError(f"{p} is not a batch settings record", field="settings", value=str(p),
                                  allowed=SETTINGS_SCHEMA, hint=FORCE_HINT)
    return d


def has_results(out: Path) -> bool:
    """True when ``out`` holds plan or error files of some case."""
    return any(out.glob("*" + PLAN_SUFFIX)) or any(out.glob("*" + ERROR_SUFFIX))


def check_settings(out: Path, new: dict, *, force: bool = False) -> list[str]:
    """Compare ``new`` with the settings recorded in ``out`` and record ``new`` (problem files merged).

    Returns the differences (empty when the settings are the same or nothing was recorded); with
    ``force`` they are logged and the new settings recorded -- the caller then plans every case again.
    A folder with results but no record (an older ffplan) is taken to have ``new``'s settings.

    Raises:
        InvalidRequestError: the settings differ (or the record is unreadable) and not ``force``
            (field ``settings``, value the differing keys, the message naming each difference).
    """
    out = Path(out)
    try:
        old = read_settings(out)
        diffs = differences(old, new) if old is not None else []
    except InvalidRequestError as exc:
        if not force:
            raise
        old, diffs = None, [f"unreadable settings record ({exc.message})"]
    if old is None and not diffs and has_results(out):
        log.warning("%s has results but no %s (an older ffplan): recording this run's settings", out, SETTINGS_NAME)
    if diffs and not force:
        raise InvalidRequestError(f"{out} was planned with other settings: " + "; ".join(diffs), field="settings",
                                  value=sorted({d.split(":", 1)[0] for d in diffs}),
                                  allowed=f"the settings recorded in {settings_path(out)}", hint=FORCE_HINT)
    if diffs:
        log.warning("--force: planning every case again with other settings than %s: %s", out, "; ".join(diffs))
    merged = dict(new)
    merged["problems"] = {**((old or {}).get("problems") or {}), **(new.get("problems") or {})}
    if old is None or diffs or canonical_json(merged) != canonical_json(old):
        write_json_atomic(settings_path(out), merged, indent=1)
    return diffs
