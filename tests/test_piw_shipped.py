"""ffplan.planner.planning.piw_shipped: the planning PIW analyses shipped as package data are
current, equal a fresh computation, and answer a cache that has never analysed the robot."""
from __future__ import annotations

import json

import numpy as np

from ffplan.planner.analysis.piw import piw_band, planning_args, planning_piw
from ffplan.planner.analysis.piw_cache import SHIPPED_DIR, PIWCache, cache_key, load_file, shipped_key
from ffplan.planner.planning.piw_shipped import needed, write_shipped
from ffplan.planner.planning.pipeline import needs_piw
from ffplan.planner.problem.loading import list_problems, load_problem

TOL_M = 1e-9        # radii and intervals, fresh vs shipped (other library versions: rounding) [m]
TOL_RAD = 1e-9      # stored singular configurations [rad]
REGENERATE = "python -m ffplan.planner.planning.piw_shipped"


def _shipped_path(name: str, joint: bool):
    """``(robot, args, path)`` of the shipped planning analysis of a shipped problem."""
    robot = load_problem(name).robot_model()
    args = planning_args(robot, joint)
    return robot, args, SHIPPED_DIR / f"{shipped_key(cache_key(robot, args)[1])}.json"


def test_every_shipped_problem_finds_its_analysis_shipped(tmp_path):
    """The set-up of every shipped problem (what plan() analyses first) reads the shipped
    analyses and computes nothing."""
    cache = PIWCache(tmp_path / "empty")
    for name, _ in list_problems():
        pr = load_problem(name)
        if needs_piw(pr):
            piw_band(pr, cache=cache)
    assert cache.stats["computed"] == 0 and cache.stats["shipped"] >= 4, cache.stats


def test_every_analysis_the_shipped_problems_need_is_shipped_and_current():
    need = needed()
    assert {load_problem(n).robot for n, _ in need} == {"planar2", "planar3", "spatial6", "spatial7"}
    for name, joint in need:
        robot, args, path = _shipped_path(name, joint)
        assert path.is_file(), f"{name}: no current shipped analysis ({path.name}); run {REGENERATE}"
        assert load_file(path, robot, args, shipped=True) is not None, f"{name}: {path.name} rejected"
    assert len(list(SHIPPED_DIR.glob("*.json"))) == len(need), f"stale files in {SHIPPED_DIR}: run {REGENERATE}"


def test_a_cache_that_never_analysed_the_robot_reads_the_shipped_analysis(tmp_path):
    name, joint = next((n, j) for n, j in needed() if load_problem(n).robot == "planar3")
    cache = PIWCache(tmp_path / "empty")
    res = planning_piw(load_problem(name).robot_model(), joint, cache=cache)
    assert cache.stats == {"memory": 0, "disk": 0, "shipped": 1, "computed": 0}
    assert res.piw_intervals and not list((tmp_path / "empty").glob("*.json"))


def test_a_tampered_shipped_file_is_not_trusted(tmp_path):
    name, joint = needed()[0]
    robot, args, path = _shipped_path(name, joint)
    d = json.loads(path.read_text())
    d["result"]["piw_intervals"][0][1] += 0.1
    bad = tmp_path / path.name
    bad.write_text(json.dumps(d))
    assert load_file(bad, robot, args, shipped=True) is None
    d = json.loads(path.read_text())
    d["key_material"]["code"] = "0" * 64                # made by other analysis code
    bad.write_text(json.dumps(d))
    assert load_file(bad, robot, args, shipped=True) is None
    # a shipped file is not a user cache file (its key leaves out the library versions)
    assert load_file(path, robot, args, shipped=False) is None


def test_the_shipped_analyses_are_what_a_fresh_computation_gives(tmp_path):
    """write_shipped recomputes every analysis from scratch: the same files, the same numbers."""
    files = write_shipped(tmp_path)
    assert sorted(f.name for f in files) == sorted(f.name for f in SHIPPED_DIR.glob("*.json"))
    for f in files:
        fresh, shipped = json.loads(f.read_text()), json.loads((SHIPPED_DIR / f.name).read_text())
        a, b = fresh["result"], shipped["result"]
        for k in ("reachable", "pdw_intervals", "piw_intervals"):
            assert np.allclose(a[k], b[k], rtol=0, atol=TOL_M), (f.name, k)
        assert np.allclose(a["singular"]["q"], b["singular"]["q"], rtol=0, atol=TOL_RAD), f.name
        print(f"\n{fresh['key_material']['args']['joint_range']} {f.name[:12]}: PIW "
              f"{fresh['result']['piw_intervals']} recomputed = shipped")


def test_the_environment_can_turn_the_shipped_analyses_off(tmp_path, monkeypatch):
    cache = PIWCache(tmp_path)
    assert cache.shipped
    monkeypatch.setenv("FFPLAN_PIW_SHIPPED", "0")
    assert not cache.shipped and PIWCache(tmp_path, shipped=True).shipped
