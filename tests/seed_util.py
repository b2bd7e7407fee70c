"""Independent checks of seeds for the seed tests: every claim of a seed is re-checked from its
knots alone — the base motion by :func:`ffplan.planner.model.simulate.free_floating` (pinocchio,
RK4), sigma_min by :func:`ffplan.planner.model.momentum.sigma_min`, the PIW by
:func:`ffplan.planner.analysis.piw.planning_piw` applied to the replayed end-effector positions
in W, obstacle clearance from pinocchio joint placements."""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ffplan.planner.analysis.piw import planning_piw
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.simulate import free_floating, hermite
from ffplan.planner.planning.ompl_seed import WORKSPACE_REPLAY_TOL

TOL_SEED_EE_M = 1e-3        # OMPL seed: final end effector within this of the goal [m]
TOL_REPLAY = 1e-7           # seed base/ee vs an independent replay of its knots (RK4 with other
                            # substeps: their discretisation errors are far below this)
TOL_REPLAY_WORKSPACE = 2 * WORKSPACE_REPLAY_TOL   # the same for the workspace seed (replayed to that)
TOL_IK_M = 1e-9             # straight seed, free-flying: IK end point on the goal [m]
SAMPLES = 8                 # check samples per knot interval
MIN_LINK_CLEARANCE_M = 0.0  # link points outside every obstacle


def replay(p, s, samples=SAMPLES):
    """Dense samples of the seed's knot trajectory: (q, base, ee) with an independent replay."""
    r = p.robot_model()
    N = len(s.t) - 1
    tt = np.linspace(s.t[0], s.t[-1], N * samples + 1)
    if p.free_floating:
        res = free_floating(r, s.t, s.q, s.qd, p.start.base, substeps=4 * samples, t_out=tt)
        return res.q, res.base, res.ee
    qs, _, _ = hermite(s.t, s.q, s.qd, tt)
    b = np.tile(p.start.base, (len(tt), 1))
    return qs, b, np.array([r.ee_position(p.start.base, qq) for qq in qs])


def link_clearance(p, base, q):
    """Smallest distance of the arm (segments between joint origins and the ee) to the obstacles:
    exact segment-sphere distance (the shipped obstacles are spheres), dense points for boxes."""
    r = p.robot_model()
    pin.framesForwardKinematics(r.model, r.data, r.qfull(base, q))
    pts = [r.data.oMi[j].translation[: r.ee_dim].copy() for j in range(2, r.model.njoints)]
    pts.append(r.data.oMf[r.ee_id].translation[: r.ee_dim].copy())
    best = np.inf
    for o in p.obstacles:
        for a, b in zip(pts[:-1], pts[1:]):
            if o.type == "sphere":
                s = np.clip((o.center - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
                d = np.linalg.norm(a + s * (b - a) - o.center) - o.radius
            else:
                d = min(o.distance((1 - s) * a + s * b) for s in np.linspace(0, 1, 401))
            best = min(best, d)
    return best


def verify(p, s, *, piw: bool):
    r = p.robot_model()
    N = p.horizon.intervals
    assert s.t.shape == (N + 1,) and s.q.shape == (N + 1, r.n) and s.qd.shape == (N + 1, r.n)
    assert s.base.shape == (N + 1, r.pose_dim) and s.ee.shape == (N + 1, r.ee_dim)
    assert np.allclose(s.q[0], p.start.q) and not s.qd[0].any() and not s.qd[-1].any()
    qs, bases, ees = replay(p, s)
    # the seed's own base / ee are those of a replay of its knots
    tol = TOL_REPLAY_WORKSPACE if "(workspace)" in s.planner_name else TOL_REPLAY
    assert np.abs(bases[::SAMPLES] - s.base).max() < tol
    assert np.abs(ees[::SAMPLES] - s.ee).max() < tol
    margin = max(p.solver.sigma_margin, 0.02)
    if p.free_floating:
        sig = np.array([mo.sigma_min(r, qq) for qq in qs])
    else:
        sig = np.array([np.linalg.svd(mo.fixed_base_jacobian(r, qq, rows=mo.singularity_rows(r)),
                                      compute_uv=False)[-1] for qq in qs])
    assert sig.min() >= margin, sig.min()
    assert np.all(qs >= r.lower) and np.all(qs <= r.upper)
    clear = min(link_clearance(p, b, qq) for b, qq in zip(bases, qs))
    assert clear > MIN_LINK_CLEARANCE_M
    inside = None
    if piw:
        ws = planning_piw(r, True)
        c0 = p.start_com()
        inside = [ws.in_piw(x, com=c0) for x in ees]
        assert all(inside), f"{inside.count(False)} samples outside the PIW"
    err = s.ee_error(p.goal.ee_position)
    print(f"{p.name}: {s.planner_name}, rng_seed {s.rng_seed}, path {s.path_length:.3f}, "
          f"final ee error {err:.2e} m, min sigma {sig.min():.4f} (>= {margin}), "
          f"min link clearance {clear:.4f} m, in PIW {None if inside is None else all(inside)}, "
          f"max rate/limit {s.checks.get('max_rate_ratio'):.2f}, {s.plan_time_s:.2f} s")
    return err
