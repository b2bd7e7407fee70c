"""Resume: is a case already done in the output folder?

A case is skipped when ``<id>.plan.json`` exists, parses, names the case (``extra.batch.case_id``),
is ``solved`` and passes :func:`ffplan.planner.results.replay.replay`.  Anything else (missing,
unreadable, failed, not replaying, an earlier error) is planned again.  With worker processes the
replays run in the workers (:func:`verify_request` as a pool *call* task, :data:`VERIFY_CALL`).
"""
from __future__ import annotations

from pathlib import Path

from ffplan.planner.batch.cases import Case
from ffplan.planner.batch.report import CaseResult, finite_number
from ffplan.planner.batch.store import plan_path
from ffplan.planner.errors import FFPlanError
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay

VERIFY_CALL = "ffplan.planner.batch.resume:verify_request"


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
    if meta.get("case_id") != case.id:
        return None, f"plan file names case {meta.get('case_id')!r}"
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


def verify_request(args: dict) -> dict:
    """Worker side of the resume check of ``args = {"out": DIR, "case": Case}``:
    ``{"result": CaseResult | None, "reason": str}``."""
    try:
        r, why = check_done(Path(args["out"]), args["case"])
    except Exception as exc:  # noqa: BLE001 -- an unexpected failure only means "plan it again"
        r, why = None, f"check failed: {type(exc).__name__}: {exc}"
    return {"result": r, "reason": why}
