"""ffplan.planner.batch.report: the summary figures, the table and the summary files."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from ffplan.planner.batch.cases import make_case
from ffplan.planner.batch.report import (CSV_FIELDS, SUMMARY_SCHEMA, CaseResult, finite_number, format_summary,
                                         percentile, summarize, write_summary)

SEED = 11


def _result(i, status="solved", t=None, fuel=None, att=None, code=None):
    case = make_case("planar3-reach", {"goal": {"ee_position": [0.5, 0.01 * i]}})
    m = {"solve_time_s": t, "fuel": fuel, "base_attitude_change_rad": att}
    err = None if status == "solved" else {"code": code, "message": "x"}
    return CaseResult(case, status, error=err, metrics=m, wall_s=t)


def test_summary_figures_match_numpy():
    rng = np.random.default_rng(SEED)
    t = rng.uniform(0.01, 0.5, 37)
    fuel = rng.uniform(0.1, 2.0, 37)
    att = rng.uniform(0, 1e-3, 37)
    rs = [_result(i, t=t[i], fuel=fuel[i], att=att[i]) for i in range(37)]
    rs += [_result(100 + i, "failed", code=c) for i, c in enumerate(["INFEASIBLE", "TIMEOUT", "INFEASIBLE"])]
    rs[3].resumed = True
    rs[-1].resumed = True                                    # a known failure kept from disk
    s = summarize(rs, elapsed_s=2.0)
    assert s["counts"] == {"cases": 40, "solved": 37, "failed": 3, "resumed": 1, "known_failed": 1, "planned": 38,
                           "input_errors": 0}
    assert s["errors"] == {"INFEASIBLE": 2, "TIMEOUT": 1}
    for key, x in (("solve_time_s", t), ("fuel", fuel), ("base_attitude_change_rad", att)):
        assert s[key]["n"] == 37
        assert s[key]["median"] == pytest.approx(np.median(x), rel=1e-12)
        assert s[key]["p95"] == pytest.approx(np.percentile(x, 95), rel=1e-12)
        assert s[key]["max"] == pytest.approx(np.max(x), rel=1e-12)
    assert s["throughput_cases_per_s"] == pytest.approx(38 / 2.0)
    text = format_summary(s)
    assert "37 solved, 3 failed" in text and "INFEASIBLE 2" in text and "fuel" in text
    json.dumps(s, allow_nan=False)




def test_summary_files_one_row_per_case(tmp_path):
    rs = [_result(i, t=0.1 * (i + 1), fuel=1.0) for i in range(3)] + [_result(9, "failed", code="TIMEOUT")]
    s = summarize(rs, out=tmp_path, elapsed_s=1.0, workers=2)
    write_summary(tmp_path, rs, s)
    rows = list(csv.DictReader((tmp_path / "summary.csv").open()))
    assert [r["id"] for r in rows] == [r.case.id for r in rs] and tuple(rows[0]) == CSV_FIELDS
    assert rows[-1]["status"] == "failed" and rows[-1]["error_code"] == "TIMEOUT" and rows[-1]["solve_time_s"] == ""
    assert json.loads((tmp_path / "summary.json").read_text()) == json.loads(json.dumps(s))
    assert s["schema"] == SUMMARY_SCHEMA and s["failed_cases"][0]["code"] == "TIMEOUT"
    assert not list(tmp_path.glob(".*.tmp"))


def test_whole_messages_in_the_summary_files_and_table(tmp_path):
    msg = ("Ipopt converged to a point of local infeasibility: the constraints (goal, limits, margins, obstacles) "
           'cannot all hold; "quoted", with commas,\nand a second line; ' + "x" * 400 + " the end: obstacles")
    r = _result(1, "failed", code="INFEASIBLE")
    r.error = {"code": "INFEASIBLE", "message": msg}
    s = summarize([r], out=tmp_path)
    write_summary(tmp_path, [r], s)
    rows = list(csv.DictReader((tmp_path / "summary.csv").open(newline="")))
    assert rows[0]["error_message"] == msg
    assert json.loads((tmp_path / "summary.json").read_text())["failed_cases"][0]["message"] == msg
    assert msg in format_summary(s)


def test_numbers_and_percentiles():
    assert finite_number(True) is None and finite_number(float("nan")) is None and finite_number(2) == 2.0
    assert percentile([], 50) is None
    assert percentile([3.0, 1.0, 2.0], 50) == 2.0 and percentile([0.0, 10.0], 95) == pytest.approx(9.5)
