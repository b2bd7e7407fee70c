"""What each analysis figure draws (quality "fast"), read from the matplotlib Figure it saves:
panel titles and axis labels with units, the intervals and curves plotted, checked against
the numbers the figure returns and against physics computed here (singular configurations
found by this test, the attitude row of the zero-momentum map); and ``ffplan analyze``."""
from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.colors import to_rgba
from matplotlib.patches import Annulus, Circle

from ffplan.planner.cli import main as cli
from ffplan.planner.model import momentum as mo
from ffplan.planner.viz import figures
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import get_robot

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MIN_BYTES = 20_000        # a drawn figure at 130 dpi is far larger than an empty canvas
RADIUS_TOL_M = 1e-12      # a drawn ring's radii vs the interval the figure returns [m]
PDW_TOL_M = 5e-3          # a singular configuration found here lies this close to a drawn PDW ring [m]
EDM_LEAK = 0.05           # |z2 . dq| / (|z2| |dq|) along a drawn EDM line (0: no attitude change)
SING_SIGMA = 0.03         # sigma_min(J*) at points of the drawn singular curves [m/rad] ("fast" grid)
Q1_SCAN, Q2_LINES = 400, 40   # this test's search for planar2's dynamic singularities


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    """``drawn(robot, figure) -> (Figure, numbers, png path)``: each figure drawn once per module
    (captured as saved, at figures._save, after a canvas draw: ``fig.title_boxes`` keeps the
    panel titles' extents, the canvas is gone once saved), with what it returns."""
    cache = {}
    folder = tmp_path_factory.mktemp("figures")

    def get(robot: str, figure: str):
        if (robot, figure) not in cache:
            figs = []
            save = figures._save

            def keep(fig, path):
                fig.canvas.draw()
                r = fig.canvas.get_renderer()
                fig.title_boxes = [(ax.get_title(), ax.title.get_window_extent(r))
                                   for ax in fig.axes if ax.get_title()]
                figs.append(fig)
                return save(fig, path)
            figures._save = keep
            try:
                out = folder / f"{robot}_{figure}.png"
                numbers = figures.FIGURES[figure](get_robot(robot), out, quality="fast")
            finally:
                figures._save = save
            (fig,) = figs
            cache[robot, figure] = (fig, numbers, out)
        return cache[robot, figure]
    return get


def _rings(ax, color) -> list[tuple[float, float]]:
    """``(inner, outer)`` radii of the rings (Circle / Annulus patches) of face colour ``color``."""
    out = []
    for p in ax.patches:
        if not np.allclose(p.get_facecolor()[:3], to_rgba(color)[:3]):
            continue
        if isinstance(p, Annulus):
            r = p.get_radii()[0]
            out.append((r - p.get_width(), r))
        elif isinstance(p, Circle):
            out.append((0.0, p.get_radius()))
    return sorted(out)


def _inside(r, intervals, tol=0.0) -> bool:
    return any(a - tol <= r <= b + tol for a, b in intervals)


def _planar2_singular_radii(robot) -> np.ndarray:
    """|p_E - c| [m] of planar2's dynamic singularities (det J* = 0), found by this test: sign
    changes of det J* along each joint axis on Q2_LINES lines of the other, refined by bisection."""
    rows = mo.singularity_rows(robot)

    def det(q):
        return float(np.linalg.det(mo.task_jacobian(robot, q, free_floating=True, rows=rows)))
    radii = []
    scan = np.linspace(-np.pi, np.pi, Q1_SCAN)
    for axis in (0, 1):
        for other in np.linspace(-np.pi, np.pi, Q2_LINES + 2)[1:-1]:
            def at(x):
                return np.array([x, other]) if axis == 0 else np.array([other, x])
            d = np.array([det(at(x)) for x in scan])
            for i in np.nonzero(np.sign(d[:-1]) * np.sign(d[1:]) < 0)[0]:
                lo, hi = scan[i], scan[i + 1]
                for _ in range(40):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if np.sign(det(at(mid))) == np.sign(d[i]) else (lo, mid)
                radii.append(mo.ee_cm_distance(robot, at(0.5 * (lo + hi))))
    return np.array(radii)


def _check_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > MIN_BYTES
    return len(data)


@pytest.mark.parametrize("robot,figure", [("planar2", "edm"), ("planar3", "edm"),
                                          ("planar2", "workspace"), ("spatial6", "workspace"),
                                          ("planar2", "piw"), ("planar2", "singularity"),
                                          ("planar3", "singularity")])
def test_figure_renders(drawn, robot, figure):
    """The PNG is drawn; every panel title names its units and no two titles overlap; every
    labelled axis names its units."""
    fig, numbers, out = drawn(robot, figure)
    size = _check_png(out)
    titles = fig.title_boxes
    for ax in fig.axes:
        for lab in (ax.get_xlabel(), ax.get_ylabel()):
            assert not lab or "[" in lab, (figure, lab)
    assert titles and all("[" in t and "]" in t for t, _ in titles), [t for t, _ in titles]
    for i, (t1, b1) in enumerate(titles):
        for t2, b2 in titles[i + 1:]:
            assert not b1.overlaps(b2), (t1, t2)
    assert numbers["figure"] == figure
    json.dumps(numbers, default=float)
    print(f"\n{robot} {figure}: {size} bytes")


def test_piw_figure_draws_the_intervals_and_they_are_singularity_free(drawn):
    robot = get_robot("planar2")
    fig, d, _ = drawn("planar2", "piw")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x in W [m]" and ax.get_ylabel() == "y in W [m]" and "Fig. 12" in ax.get_title()
    piw, pdw = _rings(ax, "#a1d99b"), _rings(ax, "#fc9272")
    assert len(piw) == len(d["piw_intervals_m"]) >= 1 and len(pdw) == len(d["pdw_intervals_m"]) >= 1
    for drawn, given in ((piw, d["piw_intervals_m"]), (pdw, d["pdw_intervals_m"])):
        assert np.allclose(drawn, sorted(map(tuple, given)), atol=RADIUS_TOL_M, rtol=0)
    lo, hi = d["reachable_m"]
    assert np.allclose(_rings(ax, "0.9"), [(lo, hi)], atol=RADIUS_TOL_M, rtol=0)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(lab.startswith("PIW: ") and f"{piw[0][1]:.3f}" in lab for lab in labels), labels
    # physics: every dynamic singularity found here lies in a drawn PDW ring, none in a PIW ring
    R = _planar2_singular_radii(robot)
    print(f"\nplanar2: {len(R)} singular configurations, R in [{R.min():.3f}, {R.max():.3f}] m; "
          f"PDW {d['pdw_intervals_m']}, PIW {d['piw_intervals_m']}")
    assert len(R) > 40
    assert all(_inside(r, pdw, PDW_TOL_M) for r in R), [r for r in R if not _inside(r, pdw, PDW_TOL_M)][:5]
    assert not any(_inside(r, piw) for r in R)
    assert all(lo - 1e-9 <= a < b <= hi + 1e-9 for a, b in piw)


def _attitude_leak(robot, a, b) -> float:
    """|z2 . dq| / (|z2| |dq|) of the joint step a -> b (z2: the base attitude row of Z at the
    midpoint): 0 when the step leaves the spacecraft attitude unchanged."""
    z2 = mo.base_rate_map(robot, 0.5 * (np.asarray(a) + np.asarray(b)))[2]
    dq = np.asarray(b) - np.asarray(a)
    return float(abs(z2 @ dq) / (np.linalg.norm(z2) * np.linalg.norm(dq)))


def test_edm_figures_draw_attitude_free_motions(drawn):
    """planar2: the drawn minimum-disturbance lines; planar3: the drawn spine of the surface."""
    robot = get_robot("planar2")
    fig, d, _ = drawn("planar2", "edm")
    ax = fig.axes[0]
    (lc,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    segs = lc.get_segments()
    assert len(segs) >= d["lines"] >= 1
    leaks = [_attitude_leak(robot, s[0], s[1]) for s in segs if np.linalg.norm(s[1] - s[0]) > 0]
    print(f"\nplanar2 EDM: {len(segs)} segments, attitude leak max {max(leaks):.3g}, median {np.median(leaks):.2g}")
    assert np.median(leaks) < 0.1 * EDM_LEAK and np.quantile(leaks, 0.99) < EDM_LEAK
    assert (ax.get_xlabel(), ax.get_ylabel()) == (r"$q_1$ [rad]", r"$q_2$ [rad]")
    robot3 = get_robot("planar3")
    fig, d, _ = drawn("planar3", "edm")
    ax = fig.axes[0]
    (spine,) = [ln for ln in ax.get_lines() if ln.get_label() == "spine"]
    pts = np.column_stack(spine.get_data_3d())
    leaks = [_attitude_leak(robot3, a, b) for a, b in zip(pts[:-1], pts[1:]) if np.all(np.isfinite([a, b]))]
    assert len(leaks) >= 5 and max(leaks) < EDM_LEAK, max(leaks)
    assert np.min(np.linalg.norm(pts - np.asarray(d["q0"]), axis=1)) < 1e-9    # through q0


def test_singularity_figures_draw_singular_configurations(drawn):
    robot = get_robot("planar2")
    fig, d, _ = drawn("planar2", "singularity")
    ax = fig.axes[0]
    dyn = [ln for ln in ax.get_lines() if ln.get_color() == "cyan"]
    assert len(dyn) >= 1
    pts = np.array([xy for ln in dyn for xy in np.column_stack(ln.get_data())])
    sig = [mo.sigma_min(robot, q) for q in pts[:: max(1, len(pts) // 60)]]
    assert max(sig) < SING_SIGMA, max(sig)
    (box,) = [ln for ln in ax.get_lines() if ln.get_label() == "URDF joint limits"]
    x, y = box.get_data()
    assert (min(x), max(x), min(y), max(y)) == (robot.lower[0], robot.upper[0], robot.lower[1], robot.upper[1])
    robot3 = get_robot("planar3")
    fig, d, _ = drawn("planar3", "singularity")
    ax = fig.axes[0]
    (scat,) = [c for c in ax.collections if c.get_label() == "dynamic singular curves (J*)"]
    Q = np.column_stack(scat._offsets3d)
    assert len(Q) == d["points"] > 0
    sig = [mo.sigma_min(robot3, q) for q in Q[:: max(1, len(Q) // 60)]]
    assert max(sig) < SING_SIGMA, max(sig)


def test_workspace_figure_areas_are_nested_and_labelled(drawn):
    fig, d, _ = drawn("planar2", "workspace")
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    for name, words in (("fixed", "fixed spacecraft"), ("constrained", "constrained attitude"), ("free", "free")):
        assert any(lab.startswith(words) and f"({d[name]['area_m2']:.2f} m²)" in lab for lab in labels), (name, labels)
    # a base that moves (attitude held, or free) reaches less than a fixed base
    assert d["free"]["area_m2"] <= d["constrained"]["area_m2"] <= d["fixed"]["area_m2"]
    (img,) = ax.get_images()
    codes = np.asarray(img.get_array())
    cell = d["resolution_m"] ** 2
    assert np.sum(codes == 3) * cell == pytest.approx(d["free"]["area_m2"], rel=1e-9)
    fig, d, _ = drawn("spatial6", "workspace")
    ax = fig.axes[0]
    bars = sorted((round(p.get_y() + p.get_height() / 2), p.get_x(), p.get_x() + p.get_width()) for p in ax.patches)
    want = sorted([(0, *d["fixed_shell_m"]), (1, *d["constrained_shell_m"])] + [(2, a, b) for a, b in d["free_shells_m"]])
    assert np.allclose(np.array(bars, dtype=float), np.array(want, dtype=float), atol=RADIUS_TOL_M)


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


def test_planar3_edm_surface_faces_the_camera(drawn):
    from ffplan.planner.analysis import edm
    robot = get_robot("planar3")
    _, d, _ = drawn("planar3", "edm")
    k = figures.QUALITY["fast"]["surface"]
    S = edm.min_disturbance_surface(robot, np.asarray(d["q0"]), half_spine=1.5, half_rib=1.5,
                                    n_spine=k, n_rib=k)
    p = S.q.reshape(-1, 3)
    normal = np.linalg.svd(p - p.mean(axis=0))[2][-1]
    view = figures.camera_direction(*d["view_elev_azim_deg"])
    assert _angle_deg(view, normal) < 50.0
    # matplotlib's default view (elev 30, azim -60) sees this surface nearly edge-on
    assert _angle_deg(figures.camera_direction(30, -60), normal) > 70.0
