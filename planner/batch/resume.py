"""Resume: is a case already done in the output folder?

A case is skipped when ``<id>.plan.json`` exists, parses, names the case (``extra.batch.case_id``,
and ``case_key`` -- what was planned -- when recorded), is ``solved`` and passes
:func:`ffplan.planner.results.replay.replay`.  It is skipped as a *known failure*
(:func:`check_failed`) when ``<id>.error.json`` names the case the same way and its code is an
answer of the planner (INFEASIBLE, TIMEOUT, ...), not of the machinery (:data:`RETRY_CODES`: a
worker that died, an unavailable or busy service); ``--retry-failed`` plans known failures again.
Anything else (missing, unreadable, not replaying) is planned again.  With worker processes the
replays run in the workers (:func:`verify_request` as a pool *call* task, :data:`VERIFY_CALL`).
"""
from __future__ import annotations

import json
from pathlib import Path

from ffplan.planner.batch.cases import Case
from ffplan.planner.batch.report import CaseResult, finite_number
from ffplan.planner.batch.store import ERROR_SCHEMA, error_path, plan_path
from ffplan.planner.errors import FFPlanError
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay

VERIFY_CALL = "ffplan.planner.batch.resume:verify_request"
RETRY_CODES = ("INTERNAL", "UNAVAILABLE", "BUSY", "RESOURCE_LIMIT")   # failures of the machinery:
# planned again on resume (RESOURCE_LIMIT: a worker's memory cap, not the planner's answer)


def names_case(meta: dict, case: Case) -> str:
    """"" when the batch record ``meta`` of a file (``extra.batch`` or an error file) is of ``case``,
    else why not (another id, or the same id with another problem or overrides)."""
    if meta.get("case_id") != case.id:
        return f"file names case {meta.get('case_id')!r}"
    key = meta.get("case_key")
    if key and case.key and key != case.key:
        return "file was made for another problem or other overrides under this id"
    return ""


def check_done(out: Path, case: Case) -> tuple[CaseResult | None, str]:
    """A :class:`CaseResult` when ``case`` has a plan on disk that names it, is solved and replays.

    Returns ``(result, "")`` or ``(None, reason)`` (reason empty when there is no plan file).
    """
    p = plan_path(out, case.id)
    if not p.exists():
        return None, ""
    try:
        plan = Plan.load(p)
    except FFPlanError as exc:
        return None, f"unreadable plan file: {exc}"
    meta = (plan.extra or {}).get("batch", {}) if isinstance(plan.extra, dict) else {}
    why = names_case(meta if isinstance(meta, dict) else {}, case)
    if why:
        return None, "plan " + why
    if plan.status != "solved":
        return None, f"plan status {plan.status!r}"
    try:
        rep = replay(plan)
    except FFPlanError as exc:
        return None, f"replay error: {exc}"
    if not rep.passed:
        return None, "replay failed: " + "; ".join(rep.reasons)
    ver = dict(plan.verification or {})
    ver["max_ee_dev_m"] = rep.max_ee_dev_m
    return CaseResult(case, "solved", metrics=dict(plan.metrics or {}), verification=ver,
                      wall_s=finite_number(meta.get("wall_s")), resumed=True, file=p.name), ""


def _obj(x) -> dict:
    return dict(x) if isinstance(x, dict) else {}


def check_failed(out: Path, case: Case) -> tuple[CaseResult | None, str]:
    """A failed :class:`CaseResult` (``resumed``) when ``<id>.error.json`` is a known failure of ``case``.

    Returns ``(result, "")`` or ``(None, reason)`` (reason empty when there is no error file).
    """
    p = error_path(out, case.id)
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        return None, ""
    except (OSError, ValueError) as exc:
        return None, f"unreadable error file: {exc}"
    if not isinstance(doc, dict) or doc.get("schema") != ERROR_SCHEMA or not isinstance(doc.get("error"), dict):
        return None, f"error file is not {ERROR_SCHEMA}"
    why = names_case(doc, case)
    if why:
        return None, "error " + why
    code = doc["error"].get("code")
    if code in RETRY_CODES or not isinstance(code, str):
        return None, f"earlier failure {code} is not the planner's answer"
    return CaseResult(case, "failed", error=doc["error"], metrics=_obj(doc.get("metrics")),
                      verification=_obj(doc.get("verification")), wall_s=finite_number(doc.get("wall_s")),
                      resumed=True, file=p.name), ""


def verify_request(args: dict) -> dict:
    """Worker side of the resume check of ``args = {"out": DIR, "case": Case}``:
    ``{"result": CaseResult | None, "reason": str}``."""
    try:
        r, why = check_done(Path(args["out"]), args["case"])
    except Exception as exc:  # noqa: BLE001 -- an unexpected failure only means "plan it again"
        r, why = None, f"check failed: {type(exc).__name__}: {exc}"
    return {"result": r, "reason": why}
