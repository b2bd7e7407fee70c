"""Each analysis figure renders to a non-empty PNG (quality "fast"), and ``ffplan analyze`` works."""
from __future__ import annotations

import json

import numpy as np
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
def test_figure_renders(tmp_path, monkeypatch, robot, figure):
    """The PNG is drawn; every panel title names its units and no two titles overlap."""
    drawn = []
    save = figures._save

    def keep(fig, out):
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        drawn.append([(ax.get_title(), ax.title.get_window_extent(r)) for ax in fig.axes if ax.get_title()])
        return save(fig, out)
    monkeypatch.setattr(figures, "_save", keep)
    out = tmp_path / f"{robot}_{figure}.png"
    numbers = figures.FIGURES[figure](get_robot(robot), out, quality="fast")
    size = _check_png(out)
    (titles,) = drawn
    assert titles and all("[" in t and "]" in t for t, _ in titles), [t for t, _ in titles]
    for i, (t1, b1) in enumerate(titles):
        for t2, b2 in titles[i + 1:]:
            assert not b1.overlaps(b2), (t1, t2)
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


def _angle_deg(u, v) -> float:
    u, v = np.asarray(u, float), np.asarray(v, float)
    return float(np.degrees(np.arccos(abs(u @ v) / np.linalg.norm(u) / np.linalg.norm(v))))


@pytest.mark.parametrize("normal", [(0.93, 0.35, 0.065), (0.0, 0.0, 1.0), (-0.3, 0.8, -0.5)])
def test_surface_view_is_not_edge_on(normal):
    """A tilted plane of points (seeded noise) is viewed within 50 deg of its normal (edge-on: 90)."""
    rng = np.random.default_rng(3)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    uv = rng.uniform(-1, 1, size=(200, 2))
    pts = uv[:, :1] * a + uv[:, 1:] * b + 1e-3 * rng.normal(size=(200, 1)) * n
    elev, azim = figures.surface_view(pts)
    ang = _angle_deg(figures.camera_direction(elev, azim), n)
    assert ang < 50.0, (elev, azim, ang)
    assert _angle_deg(figures.camera_direction(*figures.surface_view(pts, tilt=(0, 0))), n) < 1.0


def test_planar3_edm_surface_faces_the_camera(tmp_path):
    from ffplan.planner.analysis import edm
    robot = get_robot("planar3")
    d = figures.fig_edm(robot, tmp_path / "s.png", quality="fast")
    k = figures.QUALITY["fast"]["surface"]
    S = edm.min_disturbance_surface(robot, np.asarray(d["q0"]), half_spine=1.5, half_rib=1.5,
                                    n_spine=k, n_rib=k)
    p = S.q.reshape(-1, 3)
    normal = np.linalg.svd(p - p.mean(axis=0))[2][-1]
    view = figures.camera_direction(*d["view_elev_azim_deg"])
    assert _angle_deg(view, normal) < 50.0
    # matplotlib's default view (elev 30, azim -60) sees this surface nearly edge-on
    assert _angle_deg(figures.camera_direction(30, -60), normal) > 70.0
