"""The only writer of a batch's output folder: answers become files and :class:`CaseResult` s."""
from __future__ import annotations

import logging
import time
from pathlib import Path

from ffplan.planner.batch.cases import Case
from ffplan.planner.batch.progress import Progress
from ffplan.planner.batch.report import CaseResult, finite_number
from ffplan.planner.batch.store import ERROR_SCHEMA, error_path, plan_path, unlink_if_there
from ffplan.planner.results.plan import SCHEMA as PLAN_SCHEMA
from ffplan.planner.results.plan import write_json_atomic

log = logging.getLogger(__name__)


class Writer:
    """Turns answers into files and :class:`CaseResult` (parent side; the only writer)."""

    def __init__(self, out: Path, progress: Progress):
        self.out = out
        self.progress = progress
        self.results: dict[str, CaseResult] = {}
        self.t0 = time.monotonic()
        self.not_replaying = 0

    def _kept(self, case: Case, r: CaseResult | None, counter: str) -> bool:
        """Keep the result found on disk for ``case`` (counted under ``counter``); False when none."""
        if r is None:
            return False
        self.results[case.id] = r
        self.progress.update(**{counter: 1})
        return True

    def resumed(self, case: Case, r: CaseResult | None, why: str) -> bool:
        """Record the resume check of ``case``; True when it is done (a replaying plan on disk)."""
        if self._kept(case, r, "resumed"):
            return True
        if why:
            self.not_replaying += 1
            log.warning("case %s: planning again (%s)", case.id, why)
        return False

    def known_failure(self, case: Case, r: CaseResult | None, why: str) -> bool:
        """Record the known-failure check of ``case``; True when its error file is kept (not planned)."""
        if self._kept(case, r, "known_failed"):
            return True
        if why:
            log.info("case %s: planning again (%s)", case.id, why)
        return False

    def record(self, case: Case, res: dict) -> CaseResult:
        """Write the answer ``res`` of ``case``: ``{"plan": plan dict} | {"error": {...}}`` with
        ``"wall_s"`` [s] and optionally ``"cold_retry"``.  A solved plan (with ``extra.batch``
        naming the case) replaces any error file of the case; anything else becomes
        ``<id>.error.json`` and removes a plan file of the case."""
        wall = finite_number(res.get("wall_s"))
        batch_meta = {"case_id": case.id, "case_key": case.key, "source": case.source, "overrides": case.overrides,
                      "label": case.label, "wall_s": wall}
        if res.get("cold_retry"):
            batch_meta["cold_retry"] = res["cold_retry"]
        pp, ep = plan_path(self.out, case.id), error_path(self.out, case.id)
        plan = res.get("plan")
        if plan is not None and plan.get("schema") == PLAN_SCHEMA and plan.get("status") == "solved":
            plan = dict(plan)
            extra = dict(plan.get("extra") or {})
            extra["batch"] = batch_meta
            plan["extra"] = extra
            write_json_atomic(pp, plan)
            unlink_if_there(ep)
            r = CaseResult(case, "solved", metrics=dict(plan.get("metrics") or {}),
                           verification=dict(plan.get("verification") or {}), wall_s=wall, file=pp.name)
        else:
            if plan is not None:
                err = plan.get("error") or {"code": "SOLVER_FAILED", "message": f"plan status {plan.get('status')!r}"}
                metrics = dict(plan.get("metrics") or {})
                ver = dict(plan.get("verification") or {})
            else:
                err = res.get("error") or {"code": "INTERNAL", "message": "no answer"}
                metrics, ver = {}, {}
            doc = {"schema": ERROR_SCHEMA, "case_id": case.id, "case_key": case.key, "problem": case.problem,
                   "overrides": case.overrides, "source": case.source, "label": case.label, "status": "failed",
                   "error": err, "metrics": metrics, "verification": ver, "wall_s": wall}
            if res.get("cold_retry"):
                doc["cold_retry"] = res["cold_retry"]
            write_json_atomic(ep, doc, indent=1)
            unlink_if_there(pp)
            r = CaseResult(case, "failed", error=err, metrics=metrics, verification=ver, wall_s=wall, file=ep.name)
        r.finished_s = time.monotonic() - self.t0
        self.results[case.id] = r
        self.progress.update(solved=int(r.status == "solved"), failed=int(r.status != "solved"))
        log.debug("case %s: %s", case.id, r.status if r.error is None else r.error.get("code"))
        return r
