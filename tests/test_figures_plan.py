"""ffplan.planner.viz.figures_plan: what the plan figure draws (panels, units, limits, snapshots)."""
from __future__ import annotations

import numpy as np
import pytest
from matplotlib.patches import Circle

from ffplan.planner.model.robot import get_robot
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.viz import figures_plan as fp
from plan_util import make_plan

N_SNAP = 5


def _legend_labels(ax) -> list[str]:
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg else []


def _by_title(fig, words: str):
    axs = [ax for ax in fig.axes if words in ax.get_title()]
    assert len(axs) == 1, [ax.get_title() for ax in fig.axes]
    return axs[0]


@pytest.fixture(scope="module")
def planar():
    plan = make_plan("planar3", T=2.0, N=8)
    plan.metrics["base_attitude_change_rad"] = 1.33e-31          # numerical noise
    plan.metrics["ee_error_m"] = 2e-4
    fig = fp.plan_figure(plan, problem="planar3-obstacle", n_snapshots=N_SNAP)
    yield plan, fig
    import matplotlib.pyplot as plt
    plt.close(fig)


@pytest.fixture(scope="module")
def spatial():
    plan = make_plan("spatial7", T=2.0, N=6)
    fig = fp.plan_figure(plan, n_snapshots=N_SNAP)
    yield plan, fig
    import matplotlib.pyplot as plt
    plt.close(fig)


def test_every_panel_title_has_units(planar, spatial):
    for _, fig in (planar, spatial):
        titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
        assert len(titles) >= 5
        assert all("[" in t and "]" in t for t in titles), titles


def test_noise_is_shown_as_zero_in_the_title(planar):
    title = planar[1]._suptitle.get_text()
    assert "attitude change 0 rad" in title and "e-31" not in title and "ee error 0.0002 m" in title


def test_spatial_plans_get_separate_xy_and_xz_panels(planar, spatial):
    assert [ax.get_title() for ax in planar[1].axes if "arm over time" in ax.get_title()] == \
        [f"arm over time, x-y plane [m] ({N_SNAP} snapshots)"]
    xy = _by_title(spatial[1], "x-y plane")
    xz = _by_title(spatial[1], "x-z plane")
    assert (xy.get_xlabel(), xy.get_ylabel()) == ("x in W [m]", "y in W [m]")
    assert (xz.get_xlabel(), xz.get_ylabel()) == ("x in W [m]", "z in W [m]")
    plan = spatial[0]
    goal = np.asarray(plan.goal["ee_position"], float)
    for ax, (i, j) in ((xy, (0, 1)), (xz, (0, 2))):
        star = [ln for ln in ax.lines if ln.get_label() == "goal"]
        assert len(star) == 1
        assert np.allclose([star[0].get_xdata()[0], star[0].get_ydata()[0]], goal[[i, j]])
        trace = [ln for ln in ax.lines if ln.get_label() == "end-effector trace"][0]
        ee = np.asarray(plan.ee)
        assert np.allclose([trace.get_xdata()[-1], trace.get_ydata()[-1]], ee[-1, [i, j]], atol=1e-6)


def test_snapshots_draw_the_arm_at_each_time(planar):
    plan, fig = planar
    ax = _by_title(fig, "arm over time")
    robot = get_robot("planar3")
    arm = [ln for ln in ax.lines if ln.get_linewidth() == pytest.approx(2.2)]
    n_segments = robot.n                                  # a serial chain: n links, the last to the ee
    assert len(arm) == N_SNAP * n_segments
    colors = {tuple(ln.get_color()) for ln in arm}
    assert len(colors) == N_SNAP                         # one colour per time
    # the last snapshot's last link ends at the plan's final end effector
    last = arm[-1]
    assert np.allclose([last.get_xdata()[1], last.get_ydata()[1]], np.asarray(plan.ee)[-1], atol=1e-6)
    assert {"spacecraft", "arm", "system CM", "end-effector trace", "start", "goal",
            "obstacle"} <= set(_legend_labels(ax))
    obstacle = load_problem("planar3-obstacle").obstacles[0]
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == 1 and np.allclose(circles[0].center, obstacle.center)
    assert circles[0].radius == pytest.approx(obstacle.radius)


def test_limits_are_drawn_with_legends(planar, spatial):
    plan, fig = planar
    L = load_problem("planar3-obstacle").limits
    q_ax, qd_ax = _by_title(fig, "joint angles [rad]"), _by_title(fig, "joint rates [rad/s]")
    assert "position limits (problem planar3-obstacle)" in _legend_labels(q_ax)
    assert "rate limits (problem planar3-obstacle)" in _legend_labels(qd_ax)
    assert set(plan.joint_names) <= set(_legend_labels(q_ax)) and set(plan.joint_names) <= set(_legend_labels(qd_ax))
    dashed = lambda ax: sorted({round(float(ln.get_ydata()[0]), 9) for ln in ax.lines  # noqa: E731
                                if ln.get_linestyle() == "--"})
    assert dashed(q_ax) == sorted({round(float(v), 9) for v in np.r_[L.lower, L.upper]})
    assert dashed(qd_ax) == sorted({round(float(v), 9) for v in np.r_[-L.rate, L.rate]})
    # without a problem: the URDF's limits
    r = get_robot("spatial7")
    sq = _by_title(spatial[1], "joint rates [rad/s]")
    assert "rate limits (URDF)" in _legend_labels(sq)
    assert dashed(sq) == sorted({round(float(v), 9) for v in np.r_[-r.velocity_limit, r.velocity_limit]})


def test_signals_cover_the_plan_span(planar):
    plan, fig = planar
    for words in ("joint angles", "joint rates", "joint torques", "base attitude"):
        ax = _by_title(fig, words)
        curves = [ln for ln in ax.lines if len(ln.get_xdata()) > 2 and ln.get_linestyle() == "-"]
        assert curves, words
        for ln in curves:
            x = np.asarray(ln.get_xdata(), float)
            assert x[0] == pytest.approx(plan.t[0]) and x[-1] == pytest.approx(plan.t[-1]), words
    q_ax = _by_title(fig, "joint angles")
    j1 = [ln for ln in q_ax.lines if ln.get_label() == plan.joint_names[0]][0]
    assert np.allclose(np.interp(plan.t, j1.get_xdata(), j1.get_ydata()), np.asarray(plan.q)[:, 0], atol=1e-9)


def test_plot_plan_writes_a_png(tmp_path):
    out = fp.plot_plan(make_plan("planar2", T=1.0, N=4), tmp_path / "p.png", n_snapshots=3)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
