"""Workspaces (Sec. IV-B) checked against pinocchio forward kinematics, and PIW inside the free
workspace (Sec. VI-F: "the PIW is a subset of the Free Workspace")."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import get_robot
from ffplan.planner.analysis.piw import analyze_workspace
from ffplan.planner.analysis.workspace import planar_workspaces, spatial_workspaces

RES = 0.05            # test grid resolution [m] (the docs figures use 0.02 m)
N_SAMPLES = 60_000    # joint samples for the test grids


@pytest.fixture(scope="module", params=["planar2", "planar3"])
def ws(request):
    r = get_robot(request.param)
    return r, planar_workspaces(r, resolution=RES, n_samples=N_SAMPLES, n_attitudes=72)


def _base_for_cm(robot, theta, q, com):
    """Base pose with attitude theta whose system CM is ``com`` (pinocchio CM, not the VM)."""
    c_local = robot.com(np.array([0.0, 0.0, theta]), q)
    return np.array([com[0] - c_local[0], com[1] - c_local[1], theta])


def test_grids_contain_the_pinocchio_end_effector(ws):
    r, w = ws
    rng = np.random.default_rng(1)
    q = np.array([r.random_q(rng, margin=0.0) for _ in range(300)])
    fixed = np.array([r.ee_position(w.base0, qq) for qq in q])
    cons = np.array([r.ee_position(_base_for_cm(r, w.base0[2], qq, w.com), qq) for qq in q])
    assert w.fixed.contains(fixed).all()
    assert w.constrained.contains(cons).all()
    d = w.to_dict()
    print(f"\n{r.name} (cells {RES} m): areas fixed {d['fixed']['area_m2']:.2f}, constrained "
          f"{d['constrained']['area_m2']:.2f}, free {d['free']['area_m2']:.2f} m^2; free radius about "
          f"the CM {d['free']['radius_about_cm_m'][0]:.3f}..{d['free']['radius_about_cm_m'][1]:.3f} m")


def test_workspace_ordering(ws):
    """Free within constrained; constrained smaller than fixed (Fig. 4); free rotation invariant."""
    r, w = ws
    assert not np.any(w.free.occupied & ~w.constrained.occupied)
    assert w.free.area < w.constrained.area < w.fixed.area
    assert w.free.area > 0.2 * w.constrained.area
    # free workspace is (nearly) invariant under rotations about the CM
    C = w.free.centres()[w.free.occupied]
    c = w.com[:2]
    for th in (0.7, 2.0):
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        inside = w.free.contains((C - c) @ R.T + c)
        assert inside.mean() > 0.97


def test_free_workspace_points_reachable_at_any_attitude(ws):
    """Cells of the free workspace are reached (damped least squares on pinocchio's FK with the
    CM held at com) for several base attitudes, to within one cell."""
    r, w = ws
    rng = np.random.default_rng(3)
    C = w.free.centres()[w.free.occupied]
    pts = C[rng.choice(len(C), 4, replace=False)]
    for p in pts:
        for theta in (0.0, 2.1, -2.4):
            best = np.inf
            for _ in range(8):
                q = r.random_q(rng)
                for _ in range(60):
                    b = _base_for_cm(r, theta, q, w.com)
                    e = p - r.ee_position(b, q)
                    if np.linalg.norm(e) < 1e-6:
                        break
                    J = np.empty((2, r.n))
                    for k in range(r.n):
                        dq = np.zeros(r.n)
                        dq[k] = 1e-7
                        J[:, k] = (r.ee_position(_base_for_cm(r, theta, q + dq, w.com), q + dq)
                                   - r.ee_position(b, q)) / 1e-7
                    q = np.clip(q + np.linalg.solve(J.T @ J + 1e-4 * np.eye(r.n), J.T @ e),
                                r.lower, r.upper)
                best = min(best, float(np.linalg.norm(p - r.ee_position(_base_for_cm(r, theta, q, w.com), q))))
                if best < 1e-6:
                    break
            assert best < RES


def test_piw_is_inside_the_free_workspace(ws):
    r, w = ws
    piw = analyze_workspace(r, margin=0.05, n_grid=40, n_samples=600, n_refine=24)
    C = w.free.centres().reshape(-1, 2)
    d = np.linalg.norm(C - w.com[:2], axis=1)
    # cells lying wholly in the PIW (centre radius +- half the cell diagonal)
    h = RES / np.sqrt(2)
    m = np.array([piw.radius_in_piw(x - h) and piw.radius_in_piw(x + h) for x in d])
    assert m.any()
    frac = w.free.occupied.reshape(-1)[m].mean()
    print(f"\n{r.name}: {m.sum()} PIW cells, {frac:.3f} of them in the free workspace")
    assert frac == 1.0


def test_spatial_shells():
    r = get_robot("spatial6")
    w = spatial_workspaces(r, n_samples=40_000, n_directions=60)
    d = w.to_dict()
    print(f"\nspatial6 shells about the CM: fixed {d['fixed_shell_m']}, constrained "
          f"{d['constrained_shell_m']}, free {d['free_shells_m']}")
    lo, hi = w.constrained_shell
    piw = analyze_workspace(r, margin=0.05, n_samples=200, n_refine=4)
    assert lo >= piw.reachable[0] - 1e-9 and hi <= piw.reachable[1] + 1e-9
    assert hi > 0.95 * piw.reachable[1]
    for a, b in w.free_shells:
        assert lo - 0.05 <= a < b <= hi + 0.05
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = r.random_q(rng, margin=0.0)
        p = r.ee_position(w.base0, q)
        assert w.fixed_shell[0] - 1e-9 <= np.linalg.norm(p - w.com) <= w.fixed_shell[1] + 0.05


def test_bad_input():
    with pytest.raises(InvalidRequestError):
        planar_workspaces(get_robot("spatial6"))
    with pytest.raises(InvalidRequestError):
        spatial_workspaces(get_robot("planar2"))
    with pytest.raises(InvalidRequestError):
        planar_workspaces(get_robot("planar2"), resolution=0.0)
