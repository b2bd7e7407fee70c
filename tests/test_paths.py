"""ffplan.planner.cli.paths: output files are checked before any work, with one-line errors."""
from __future__ import annotations

import pytest

from ffplan.planner.cli.main import main as cli_main
from ffplan.planner.cli.paths import check_output
from ffplan.planner.errors import InvalidRequestError


def test_check_output(tmp_path):
    assert check_output(None, "-o") is None
    assert check_output(tmp_path / "p.json", "-o") == tmp_path / "p.json"
    assert check_output("p.json", "-o").name == "p.json"          # the current folder
    with pytest.raises(InvalidRequestError) as ei:
        check_output(tmp_path / "missing" / "dir" / "p.json", "--plot")
    assert ei.value.field == "--plot" and str(tmp_path / "missing" / "dir") in str(ei.value)
    with pytest.raises(InvalidRequestError, match="is a folder"):
        check_output(tmp_path, "-o")
    (tmp_path / "f").write_text("x")
    with pytest.raises(InvalidRequestError, match="not a folder"):
        check_output(tmp_path / "f" / "p.json", "-o")


@pytest.mark.parametrize("argv", [
    ["plan", "planar3-reach", "-o", "{missing}/p.json"],
    ["plan", "planar3-reach", "--plot", "{missing}/p.png"],
    ["analyze", "planar2", "--figure", "piw", "-o", "{missing}/f.png"],
    ["simulate", "{plan}", "-o", "{missing}/r.json"],
])
def test_cli_missing_output_folder_is_one_line_and_nothing_is_created(tmp_path, capsys, argv):
    missing = tmp_path / "nope" / "deeper"
    argv = [a.format(missing=missing, plan=tmp_path / "no-plan.json") for a in argv]
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "INVALID_REQUEST" in err[0] and str(missing) in err[0]
    assert not (tmp_path / "nope").exists()


def test_analyze_output_without_figure_is_an_error(tmp_path, capsys):
    assert cli_main(["analyze", "planar2", "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--figure" in err[0] and "piw" in err[0]
    assert not (tmp_path / "x.png").exists()
