"""The batch summary: what is known of each case (:class:`CaseResult`), the figures over all
cases (:func:`summarize`), the human table (:func:`format_summary`) and the summary files
``summary.csv`` / ``summary.json`` (:func:`write_summary`)."""
from __future__ import annotations

import csv
import io
import json
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from ffplan.planner.batch.cases import Case
from ffplan.planner.results.plan import write_json_atomic, write_text_atomic

SUMMARY_SCHEMA = "ffplan/batch-summary@1"
CSV_FIELDS = ("id", "problem", "label", "source", "status", "error_code", "resumed", "solve_time_s", "wall_s",
              "ipopt_iterations", "ee_error_m", "base_attitude_change_rad", "fuel", "effort",
              "min_sigma_jstar", "max_ee_dev_m", "file", "error_message", "overrides")


@dataclass
class CaseResult:
    """What the summary knows of one case."""

    case: Case
    status: str                      # "solved" | "failed"
    error: dict | None = None        # {"code", "message", "field"?}
    metrics: dict = field(default_factory=dict)
    verification: dict = field(default_factory=dict)
    wall_s: float | None = None      # [s] in the worker, from request to answer
    resumed: bool = False            # read from disk, not planned now (a replaying plan or a known failure)
    file: str | None = None
    finished_s: float | None = None  # [s] since the batch started planning, when the answer was recorded

    def row(self) -> dict:
        m = self.metrics or {}
        e = self.error or {}
        return {"id": self.case.id, "problem": self.case.problem_name, "label": self.case.label or "",
                "source": self.case.source, "status": self.status, "error_code": e.get("code", ""),
                "resumed": int(self.resumed), "solve_time_s": m.get("solve_time_s"), "wall_s": self.wall_s,
                "ipopt_iterations": m.get("ipopt_iterations"), "ee_error_m": m.get("ee_error_m"),
                "base_attitude_change_rad": m.get("base_attitude_change_rad"), "fuel": m.get("fuel"),
                "effort": m.get("effort"), "min_sigma_jstar": m.get("min_sigma_jstar"),
                "max_ee_dev_m": (self.verification or {}).get("max_ee_dev_m"), "file": self.file or "",
                "error_message": e.get("message", ""),
                "overrides": json.dumps(self.case.overrides, sort_keys=True)}


def finite_number(x) -> float | None:
    """``x`` as a float when it is a finite number (not a bool), else None."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return None
    return float(x) if math.isfinite(x) else None


def percentile(xs: list[float], p: float) -> float | None:
    """Linear-interpolated percentile (numpy's default) of a list; None when empty."""
    if not xs:
        return None
    s = sorted(xs)
    k = (len(s) - 1) * p / 100.0
    lo, hi = int(math.floor(k)), int(math.ceil(k))
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def _stats(xs: list[float]) -> dict:
    return {"n": len(xs), "median": percentile(xs, 50), "p95": percentile(xs, 95),
            "max": max(xs) if xs else None}


def summarize(results: list[CaseResult], *, input_errors: list | None = None, out: Path | None = None,
              elapsed_s: float | None = None, workers: int | None = None, remote: str | None = None,
              interrupted: bool = False) -> dict:
    """The batch summary (schema ``ffplan/batch-summary@1``).

    ``counts``: cases, solved, failed, resumed (skipped because a replaying plan was on disk),
    known_failed (skipped because a known failure was on disk; counted in failed too), planned
    (run now), input_errors; ``errors``: failed cases by error code; ``solve_time_s``,
    ``wall_s``, ``fuel``, ``base_attitude_change_rad``, ``ee_error_m``, ``max_ee_dev_m``,
    ``ipopt_iterations``: ``{n, median, p95, max}`` over the solved cases; ``by_problem``: counts and
    median solve time per problem; ``throughput_cases_per_s`` over the cases planned in this run.
    """
    solved = [r for r in results if r.status == "solved"]
    failed = [r for r in results if r.status != "solved"]
    planned = [r for r in results if not r.resumed]

    def col(rs, key, src="metrics"):
        return [v for v in (finite_number((getattr(r, src) or {}).get(key)) for r in rs) if v is not None]

    by_problem: dict[str, dict] = {}
    for r in results:
        b = by_problem.setdefault(r.case.problem_name, {"cases": 0, "solved": 0, "failed": 0, "_t": []})
        b["cases"] += 1
        b["solved" if r.status == "solved" else "failed"] += 1
        t = finite_number((r.metrics or {}).get("solve_time_s"))
        if r.status == "solved" and t is not None:
            b["_t"].append(t)
    for b in by_problem.values():
        b["median_solve_time_s"] = percentile(b.pop("_t"), 50)
    wall_planned = [r.wall_s for r in planned if r.wall_s is not None]
    return {
        "schema": SUMMARY_SCHEMA,
        "out": str(out) if out is not None else None,
        "interrupted": interrupted,
        "workers": workers,
        "remote": remote,
        "elapsed_s": elapsed_s,
        "counts": {"cases": len(results), "solved": len(solved), "failed": len(failed),
                   "resumed": sum(r.resumed for r in solved), "known_failed": sum(r.resumed for r in failed),
                   "planned": len(planned),
                   "input_errors": len(input_errors or [])},
        "errors": dict(sorted(Counter((r.error or {}).get("code", "UNKNOWN") for r in failed).items())),
        "solve_time_s": _stats(col(solved, "solve_time_s")),
        "wall_s": _stats([r.wall_s for r in solved if r.wall_s is not None]),
        "ipopt_iterations": _stats(col(solved, "ipopt_iterations")),
        "fuel": _stats(col(solved, "fuel")),
        "base_attitude_change_rad": _stats(col(solved, "base_attitude_change_rad")),
        "ee_error_m": _stats(col(solved, "ee_error_m")),
        "max_ee_dev_m": _stats(col(solved, "max_ee_dev_m", "verification")),
        "throughput_cases_per_s": (len(planned) / elapsed_s if elapsed_s and planned else None),
        "sum_wall_planned_s": sum(wall_planned) if wall_planned else None,
        "by_problem": by_problem,
        "input_error_lines": [e.to_dict() if hasattr(e, "to_dict") else e for e in (input_errors or [])],
        "failed_cases": [{"id": r.case.id, "source": r.case.source, **(r.error or {})} for r in failed],
    }


def _fmt(x, unit="", digits=3) -> str:
    if x is None:
        return "-"
    if unit == "ms":
        return f"{1e3 * x:.1f} ms"
    return f"{x:.{digits}g}{(' ' + unit) if unit else ''}"


def format_summary(s: dict) -> str:
    """Human table of a :func:`summarize` result."""
    c = s["counts"]
    lines = []
    head = (f"batch {'(interrupted) ' if s.get('interrupted') else ''}{s.get('out') or ''}: {c['cases']} cases: "
            f"{c['solved']} solved, {c['failed']} failed; {c['resumed']} resumed from disk, "
            + (f"{c['known_failed']} known failures kept (--retry-failed plans them again), "
               if c.get("known_failed") else "")
            + f"{c['planned']} planned" + (f", {c['input_errors']} bad input lines" if c["input_errors"] else ""))
    lines.append(head)
    if s.get("elapsed_s") is not None:
        tp = s.get("throughput_cases_per_s")
        lines.append(f"  elapsed {s['elapsed_s']:.2f} s with {s.get('remote') or str(s.get('workers')) + ' worker(s)'}"
                     + (f", {tp:.2f} cases/s" if tp else ""))
    if s["errors"]:
        lines.append("  failures: " + ", ".join(f"{k} {v}" for k, v in s["errors"].items()))
    lines.append(f"  {'figure (solved cases)':<28}{'n':>5}{'median':>14}{'p95':>14}{'max':>14}")
    rows = [("solve time", "solve_time_s", "ms"), ("wall per case", "wall_s", "ms"),
            ("Ipopt iterations", "ipopt_iterations", ""), ("end-effector error [m]", "ee_error_m", ""),
            ("base attitude change [rad]", "base_attitude_change_rad", ""), ("fuel [N s + N m s]", "fuel", ""),
            ("replay ee deviation [m]", "max_ee_dev_m", "")]
    for title, key, unit in rows:
        st = s[key]
        if not st["n"]:
            continue
        lines.append(f"  {title:<28}{st['n']:>5}{_fmt(st['median'], unit):>14}{_fmt(st['p95'], unit):>14}"
                     f"{_fmt(st['max'], unit):>14}")
    if len(s["by_problem"]) > 1:
        lines.append(f"  {'problem':<28}{'cases':>7}{'solved':>8}{'failed':>8}{'median solve':>14}")
        for name, b in s["by_problem"].items():
            lines.append(f"  {name:<28}{b['cases']:>7}{b['solved']:>8}{b['failed']:>8}"
                         f"{_fmt(b['median_solve_time_s'], 'ms'):>14}")
    for f in s["failed_cases"][:10]:
        lines.append(f"  failed {f['id']} ({f.get('source', '')}): {f.get('code')}: {f.get('message', '')}")
    if len(s["failed_cases"]) > 10:
        lines.append(f"  ... and {len(s['failed_cases']) - 10} more failed cases (see summary.csv)")
    return "\n".join(lines)


def write_summary(out: Path, results: list[CaseResult], summary: dict) -> None:
    """``summary.csv`` (one row per case) and ``summary.json``, both atomically."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
    w.writeheader()
    for r in results:
        w.writerow({k: ("" if v is None else v) for k, v in r.row().items()})
    write_text_atomic(out / "summary.csv", buf.getvalue())
    write_json_atomic(out / "summary.json", summary, indent=1)
