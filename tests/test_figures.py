"""Each analysis figure renders to a non-empty PNG (quality "fast"), and ``ffplan analyze`` works."""
from __future__ import annotations

import json

import pytest

from ffplan.planner.cli import main as cli
from ffplan.planner.viz import figures
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import get_robot

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MIN_BYTES = 20_000        # a drawn figure at 130 dpi is far larger than an empty canvas


def _check_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > MIN_BYTES
    return len(data)


@pytest.mark.parametrize("robot,figure", [("planar2", "edm"), ("planar3", "edm"),
                                          ("planar2", "workspace"), ("spatial6", "workspace"),
                                          ("planar2", "piw"), ("planar2", "singularity"),
                                          ("planar3", "singularity")])
def test_figure_renders(tmp_path, robot, figure):
    out = tmp_path / f"{robot}_{figure}.png"
    numbers = figures.FIGURES[figure](get_robot(robot), out, quality="fast")
    size = _check_png(out)
    assert numbers["figure"] == figure
    json.dumps(numbers, default=float)
    print(f"\n{robot} {figure}: {size} bytes")


def test_edm_figure_needs_planar(tmp_path):
    with pytest.raises(InvalidRequestError):
        figures.fig_edm(get_robot("spatial6"), tmp_path / "x.png", quality="fast")
    with pytest.raises(InvalidRequestError):
        figures.fig_edm(get_robot("planar2"), tmp_path / "x.png", quality="best")


def test_cli_analyze(tmp_path, capsys):
    out = tmp_path / "piw.png"
    assert cli.main(["analyze", "planar2", "--figure", "piw", "--quality", "fast", "-o", str(out),
                     "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    _check_png(out)
    assert d["piw_intervals_m"] and d["pdw_intervals_m"]
    assert cli.main(["analyze", "planar2", "--quality", "fast", "--json"]) == 0
    d2 = json.loads(capsys.readouterr().out)
    assert d2["piw_intervals_m"] == d["piw_intervals_m"]
    assert cli.main(["analyze", "planar2", "--quality", "fast"]) == 0
    assert "PIW" in capsys.readouterr().out
    assert cli.main(["analyze", "planar2", "--figure", "edm"]) == 2          # no -o
    assert "INVALID_REQUEST" in capsys.readouterr().err
    assert cli.main(["analyze", "planar2", "--q0", "1,2,3"]) == 2             # wrong length
    assert cli.main(["analyze", "nosuchrobot"]) == 2
