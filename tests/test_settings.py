"""ffplan.planner.batch.settings: what a batch folder records, and a rerun with other settings."""
from __future__ import annotations

import json
import logging
import shutil

import pytest

from ffplan import __version__
from ffplan.planner.batch.cases import make_case
from ffplan.planner.batch.settings import (SETTINGS_SCHEMA, check_settings, differences, make_settings,
                                           read_settings, settings_path)
from ffplan.planner.batch.store import error_path
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import PROBLEMS_DIR

SOLVER = "svc_fake_solver:fake_plan"


def _settings(cases, **kw):
    kw.setdefault("solver", SOLVER)
    kw.setdefault("timeout_s", None)
    kw.setdefault("warm_start", True)
    kw.setdefault("set_overrides", None)
    return make_settings(cases, **kw)


def test_the_record_names_what_decides_the_answers(tmp_path):
    pf = tmp_path / "mine.toml"
    shutil.copy(PROBLEMS_DIR / "planar3-reach.toml", pf)
    cases = [make_case(str(pf)), make_case("planar3-reach")]
    s = _settings(cases, timeout_s=5, warm_start=False, set_overrides={"solver": {"time_budget_s": 60}},
                  info={"workers": 2})
    assert s["schema"] == SETTINGS_SCHEMA and s["ffplan_version"] == __version__ and s["solver"] == SOLVER
    assert s["timeout_s"] == 5.0 and s["warm_start"] is False and s["set"] == {"solver": {"time_budget_s": 60.0}}
    shipped = str(PROBLEMS_DIR / "planar3-reach.toml")      # a shipped name counts by its file's content too
    assert sorted(s["problems"]) == sorted([str(pf.resolve()), shipped])
    assert all(v.startswith("sha256:") for v in s["problems"].values())
    assert s["problems"][shipped] == s["problems"][str(pf.resolve())]       # the same bytes
    json.dumps(s, allow_nan=False)


def test_differences_name_each_setting(tmp_path):
    pf = tmp_path / "mine.toml"
    shutil.copy(PROBLEMS_DIR / "planar3-reach.toml", pf)
    base = _settings([make_case(str(pf))])
    assert differences(base, json.loads(json.dumps(base))) == []
    assert differences(base, {**base, "info": {"workers": 9}}) == []                  # informative only
    d = differences(base, _settings([make_case(str(pf))], set_overrides={"solver": {"time_budget_s": 60}},
                                    timeout_s=3.0))
    assert d == ['timeout_s: null -> 3.0', 'set: solver.time_budget_s: unset -> 60.0']
    a = _settings([], set_overrides={"horizon": {"duration": 2, "intervals": 10}, "limits": {"rate": 0.3}})
    b = _settings([], set_overrides={"horizon": {"duration": 2.5, "intervals": 10}, "goal": {"ee_position": [1, 0]}})
    assert differences(a, b) == ['set: goal.ee_position: unset -> [1.0,0.0]', 'set: horizon.duration: 2.0 -> 2.5',
                                 'set: limits.rate: 0.3 -> unset']
    assert differences(base, {**base, "ffplan_version": "9.9"}) == [f'ffplan_version: "{__version__}" -> "9.9"']
    pf.write_text(pf.read_text().replace("intervals = 20", "intervals = 21"))
    d = differences(base, _settings([make_case(str(pf))]))
    assert len(d) == 1 and d[0].startswith(f"problem file {pf.resolve()}: content changed")
    other = tmp_path / "other.toml"
    shutil.copy(PROBLEMS_DIR / "planar3-reach.toml", other)
    assert differences(base, _settings([make_case(str(other))])) == []               # a new problem is no change


def test_a_rerun_with_other_settings_is_refused_unless_forced(tmp_path):
    cases = [make_case("planar3-reach")]
    first = _settings(cases)
    assert check_settings(tmp_path, first) == [] and read_settings(tmp_path) == first
    assert check_settings(tmp_path, first) == []
    other = _settings(cases, set_overrides={"solver": {"time_budget_s": 60}})
    with pytest.raises(InvalidRequestError) as ei:
        check_settings(tmp_path, other)
    e = ei.value
    assert e.field == "settings" and e.value == ["set"] and "--force" in e.hint
    assert "set: solver.time_budget_s: unset -> 60.0" in str(e)
    assert read_settings(tmp_path) == first                                          # unchanged
    assert check_settings(tmp_path, other, force=True) == ["set: solver.time_budget_s: unset -> 60.0"]
    assert read_settings(tmp_path)["set"] == {"solver": {"time_budget_s": 60.0}}


def test_unreadable_and_missing_records(tmp_path, caplog):
    cases = [make_case("planar3-reach")]
    new = _settings(cases)
    settings_path(tmp_path).write_text("{not json")
    with pytest.raises(InvalidRequestError) as ei:
        check_settings(tmp_path, new)
    assert ei.value.field == "settings"
    assert check_settings(tmp_path, new, force=True)[0].startswith("unreadable settings record")
    assert read_settings(tmp_path) == new
    settings_path(tmp_path).write_text(json.dumps({"schema": "other"}))
    with pytest.raises(InvalidRequestError):
        read_settings(tmp_path)
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    error_path(legacy, "x").write_text("{}")                                         # results of an older ffplan
    with caplog.at_level(logging.WARNING, logger="ffplan.planner.batch.settings"):
        assert check_settings(legacy, new) == []
    assert "no batch-settings.json" in caplog.text and read_settings(legacy) == new
