"""The PIW cache (ffplan.planner.analysis.piw_cache): memo, disk files, keys, corrupt files.

Each test uses its own PIWCache (or a fresh process), so the counts in ``cache.stats``
(answered from memory / from disk / computed) are exact.
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys

import numpy as np

from ffplan.planner.analysis.piw import analyze_workspace, planning_piw
from ffplan.planner.analysis.piw_cache import CACHE_SCHEMA, PIWCache, default_cache
from ffplan.planner.analysis.vm import VirtualManipulator
from ffplan.planner.model.robot import get_robot, load_robot
from urdf_util import with_base_mass

MARGIN = 0.05             # PDW widening [m]
N_GRID = 24               # a coarse grid: these tests are about the cache, not the numbers

_CHILD = r"""
import json, sys, time
from ffplan.planner.analysis.piw import planning_piw
from ffplan.planner.analysis.piw_cache import default_cache
from ffplan.planner.model.robot import get_robot
r = get_robot(sys.argv[1])
default_cache().shipped = False        # the disk cache, not the shipped analyses (test_piw_shipped)
t = time.perf_counter()
w = planning_piw(r, True)
dt = time.perf_counter() - t
print(json.dumps({"t": dt, "stats": default_cache().stats, "reach": w.reachable,
                  "pdw": w.pdw_intervals, "piw": w.piw_intervals, "n_singular": len(w.singular.q)}))
"""


def test_disk_cache_across_processes(tmp_path):
    """A fresh process finds the PIW of the first one on disk: nothing recomputed, same numbers."""
    env = dict(os.environ, FFPLAN_CACHE_DIR=str(tmp_path))
    out = []
    for _ in range(2):
        p = subprocess.run([sys.executable, "-c", _CHILD, "planar2"], env=env, capture_output=True,
                           text=True, timeout=300)
        assert p.returncode == 0, p.stderr
        out.append(json.loads(p.stdout.strip().splitlines()[-1]))
    cold, warm = out
    print(f"\nplanar2 planning PIW: cold process {cold['t']:.3f} s, second process {warm['t']:.4f} s")
    assert cold["stats"] == {"memory": 0, "disk": 0, "shipped": 0, "computed": 1}
    assert warm["stats"] == {"memory": 0, "disk": 1, "shipped": 0, "computed": 0}
    for k in ("reach", "pdw", "piw", "n_singular"):
        assert warm[k] == cold[k], k                   # bit-identical (JSON floats round-trip)
    assert warm["t"] < 0.2 * cold["t"]
    assert len(list((tmp_path / "piw").glob("*.json"))) == 1


def _corruptions(text):
    d = json.loads(text)
    stale = json.loads(text)
    stale["key_material"]["version"] = -1
    iv = json.loads(text)
    iv["result"]["piw_intervals"][0][1] += 0.1
    pt = json.loads(text)                              # a regular configuration as "singular"
    pt["result"]["singular"]["q"][0] = [0.4, 1.3]
    pt["result"]["singular"]["radius"][0] = float(
        VirtualManipulator.from_robot(get_robot("planar2")).radius(np.array([0.4, 1.3])))
    other = json.loads(text)
    other["key"] = "0" * 64
    assert d["schema"] == CACHE_SCHEMA
    return {"truncated": text[: len(text) // 2], "empty": "", "binary": "\x00\xff garbage",
            "json list": "[1, 2, 3]", "stale key material": json.dumps(stale),
            "tampered interval": json.dumps(iv), "regular point": json.dumps(pt),
            "other key": json.dumps(other)}


def test_corrupt_or_stale_cache_file_is_recomputed(tmp_path, caplog):
    cache = PIWCache(tmp_path)
    r = get_robot("planar2")
    ref = analyze_workspace(r, MARGIN, n_grid=N_GRID, cache=cache)
    assert cache.stats["computed"] == 1
    (path,) = list(tmp_path.glob("*.json"))
    good = path.read_text()
    cache.clear()
    assert analyze_workspace(r, MARGIN, n_grid=N_GRID, cache=cache).piw_intervals == ref.piw_intervals
    assert cache.stats == {"memory": 0, "disk": 1, "shipped": 0, "computed": 1}
    caplog.set_level(logging.DEBUG, logger="ffplan.planner.analysis.piw_cache")
    for what, bad in _corruptions(good).items():
        path.write_text(bad)
        cache.clear()
        caplog.clear()
        n0 = cache.stats["computed"]
        res = analyze_workspace(r, MARGIN, n_grid=N_GRID, cache=cache)
        assert cache.stats["computed"] == n0 + 1, f"{what}: trusted"
        assert (res.pdw_intervals, res.piw_intervals, res.reachable) == \
            (ref.pdw_intervals, ref.piw_intervals, ref.reachable), what
        assert any("rejected" in m for m in caplog.messages), what
        assert json.loads(path.read_text())["key"] == json.loads(good)["key"]    # rewritten
    print(f"\n{len(_corruptions(good))} corrupt / stale cache files recomputed and rewritten")


def test_cache_key_is_the_urdf_content_and_an_unwritable_cache_is_skipped(tmp_path):
    cache = PIWCache(tmp_path / "c")
    r = get_robot("planar2")
    a = analyze_workspace(r, MARGIN, n_grid=N_GRID, cache=cache)
    copy = tmp_path / "copy.urdf"
    shutil.copy(r.urdf_path, copy)                      # same content, other path and name
    b = analyze_workspace(load_robot(copy, "planar", "ee", name="copy"), MARGIN, n_grid=N_GRID,
                          cache=cache)
    assert cache.stats["computed"] == 1 and b.piw_intervals == a.piw_intervals
    assert b.robot_name == "copy"
    light = with_base_mass(r, 5.0, tmp_path)            # other content: recomputed, other PDW
    c = analyze_workspace(light, MARGIN, n_grid=N_GRID, cache=cache)
    assert cache.stats["computed"] == 2 and c.pdw_intervals != a.pdw_intervals
    analyze_workspace(r, MARGIN, n_grid=N_GRID, seed=1, cache=cache)   # every argument is in the
    assert cache.stats["computed"] == 3                 # key (unused by the grid method: new entry)
    (tmp_path / "file").write_text("not a folder")
    blocked = PIWCache(tmp_path / "file" / "piw")
    d = analyze_workspace(r, MARGIN, n_grid=N_GRID, cache=blocked)   # folder cannot be made
    assert blocked.stats["computed"] == 1 and d.piw_intervals == a.piw_intervals
    assert analyze_workspace(r, MARGIN, n_grid=N_GRID, cache=blocked) is d      # memo still used


def test_caches_are_separate_objects_and_the_default_follows_the_environment(tmp_path, monkeypatch):
    """Two PIWCache objects share nothing; the default instance writes under $FFPLAN_CACHE_DIR/piw
    at the time of the call; a cache without disk never writes."""
    r = get_robot("planar2")
    one, two = PIWCache(tmp_path / "one"), PIWCache(tmp_path / "two")
    x = analyze_workspace(r, MARGIN, n_grid=N_GRID, cache=one)
    assert analyze_workspace(r, MARGIN, n_grid=N_GRID, cache=one) is x
    y = analyze_workspace(r, MARGIN, n_grid=N_GRID, cache=two)
    assert y is not x and y.piw_intervals == x.piw_intervals
    assert one.stats == {"memory": 1, "disk": 0, "shipped": 0, "computed": 1}
    assert two.stats == {"memory": 0, "disk": 0, "shipped": 0, "computed": 1}
    nodisk = PIWCache(tmp_path / "nodisk", disk=False)
    analyze_workspace(r, MARGIN, n_grid=N_GRID, cache=nodisk)
    assert not (tmp_path / "nodisk").exists()
    monkeypatch.setenv("FFPLAN_CACHE_DIR", str(tmp_path / "env"))
    monkeypatch.setenv("FFPLAN_PIW_SHIPPED", "0")      # computed, not read from the shipped data
    assert default_cache().folder == tmp_path / "env" / "piw"
    default_cache().clear()
    planning_piw(r)
    assert len(list((tmp_path / "env" / "piw").glob("*.json"))) == 1
