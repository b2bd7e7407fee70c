"""ffplan.planner.cli.problems: a quick list, and --show output that is a problem file again."""
from __future__ import annotations

import json
import subprocess
import sys
import tomllib

import pytest

from ffplan.planner.cli.main import main as cli_main
from ffplan.planner.cli.problems import list_entries, to_toml
from ffplan.planner.problem.loading import list_problems, load_problem


def test_list_reads_every_shipped_file_without_validation():
    entries = list_entries()
    assert [(e["name"], e["description"]) for e in entries] == list_problems()
    for e in entries:
        p = load_problem(e["name"])                       # the validated values agree
        assert (e["mode"], e["objective"], e["robot"]) == (p.mode, p.objective.type, p.robot)


def test_list_does_not_import_the_solver_stack():
    code = ("import sys; from ffplan.planner.cli.main import main; rc = main(['problems']); "
            "heavy = [m for m in ('pinocchio', 'casadi', 'ompl', 'matplotlib') if m in sys.modules]; "
            "print(heavy, file=sys.stderr); sys.exit(rc if not heavy else 9)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "planar3-reach" in r.stdout


@pytest.mark.parametrize("name", ["planar3-obstacle", "spatial7-fuel"])
@pytest.mark.parametrize("form", ["toml", "json"])
def test_show_prints_a_problem_file_that_loads_back(tmp_path, capsys, name, form):
    """--show (TOML) and --show --json (JSON) print a file that ffplan plan reads as the same
    problem (with a --set override carried through)."""
    argv = ["problems", "--show", name, "--set", "horizon.intervals=13"] + (["--json"] if form == "json" else [])
    assert cli_main(argv) == 0
    text = capsys.readouterr().out
    path = tmp_path / f"p.{form}"
    path.write_text(text)
    want = load_problem(name, {"horizon": {"intervals": 13}}).to_dict()
    assert load_problem(str(path)).to_dict() == want
    parsed = tomllib.loads(text) if form == "toml" else json.loads(text)
    assert parsed["horizon"]["intervals"] == 13


def test_to_toml_values():
    d = {"name": 'a "q"\nb', "n": 3, "x": 1e-08, "flag": False, "skip": None,
         "t": {"v": [1.0, 2.5], "w": {"effort": 1.0}, "none": None},
         "arr": [{"type": "box", "center": [0, 1]}, {"type": "sphere", "radius": 0.5}]}
    back = tomllib.loads(to_toml(d))
    assert back == {"name": 'a "q"\nb', "n": 3, "x": 1e-08, "flag": False,
                    "t": {"v": [1.0, 2.5], "w": {"effort": 1.0}},
                    "arr": [{"type": "box", "center": [0, 1]}, {"type": "sphere", "radius": 0.5}]}
