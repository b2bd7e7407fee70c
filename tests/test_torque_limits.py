"""ffplan.planner.planning.torque_limits: the URDF's torque limits, added when a solution needs them.

The knot torques are checked against RNEA with the base acceleration that zeroes the base rows
(free-floating) or with the base held (free-flying), computed here from pinocchio's full
inertia, not from the package's H*, c*.  A planar3 copy whose URDF allows 1 N m (planar3-edm's
plan asks about 1.4 N m) shows the re-solve (free-flying: no PIW analysis of the new robot).
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from indep_util import base_twist

from ffplan.planner.model.robot import get_robot
from ffplan.planner.ocp import gauss
from ffplan.planner.ocp.blocks import get_blocks
from ffplan.planner.ocp.limit_terms import TORQUE_HEADROOM
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.planning.session import plan
from ffplan.planner.planning.torque_limits import knot_torques
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.dense_check import TORQUE_REL_TOL

TAU_TOL = 1e-9           # knot torques vs this test's RNEA [N m]
ROWS_TOL = 1e-9          # the NLP's torque rows (CasADi twin) vs the knot torques (pinocchio) [N m]
LOW_EFFORT_NM = 1.0      # the copy's URDF effort limit [N m]
BUDGET_S = 120.0         # planner budget on a loaded 2-core machine [s]


def _sol(robot, rng, N=4):
    q = robot.random_q(rng, margin=0.3)[None] + 0.1 * rng.normal(size=(N + 1, robot.n))
    return {"q": q, "qd": rng.normal(size=(N + 1, robot.n)), "u": rng.normal(size=(N, robot.n))}


def _tau_free_floating(robot, q, qd, u) -> np.ndarray:
    """Joint torques of the free-floating system: base twist of zero momentum, base
    acceleration from the base rows of M a + h = 0 (full crba / rnea)."""
    nb = robot.nb
    qf = robot.qfull(robot.identity_base(), q)
    v = np.concatenate([base_twist(robot, qf, qd), qd])
    M = pin.crba(robot.model, robot.data, qf)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.rnea(robot.model, robot.data, qf, v, np.zeros(robot.model.nv))
    ab = -np.linalg.solve(M[:nb, :nb], M[:nb, nb:] @ u + h[:nb])
    return (M @ np.concatenate([ab, u]) + h)[nb:]


@pytest.mark.parametrize("name", ["planar3-reach", "spatial7-reach", "planar3-edm"])
def test_knot_torques_are_the_dynamics(name):
    ocp = build_ocp(load_problem(name))
    robot = ocp.robot
    sol = _sol(robot, np.random.default_rng(5))
    tau = knot_torques(ocp, sol)
    assert tau.shape == (2 * len(sol["u"]), robot.n)
    for k in range(len(sol["u"])):
        for side, j in enumerate((k, k + 1)):
            if ocp.structure.free_floating:
                want = _tau_free_floating(robot, sol["q"][j], sol["qd"][j], sol["u"][k])
            else:
                z = np.zeros(robot.nb)
                want = pin.rnea(robot.model, robot.data, robot.qfull(robot.identity_base(), sol["q"][j]),
                                np.concatenate([z, sol["qd"][j]]), np.concatenate([z, sol["u"][k]]))[robot.nb:]
            assert np.allclose(tau[2 * k + side], want, atol=TAU_TOL, rtol=0), (k, side)


def test_default_limits_start_without_the_constraint_given_ones_with_it():
    assert not build_ocp(load_problem("planar3-reach")).structure.torque          # the URDF's
    assert build_ocp(load_problem("planar3-time")).structure.torque               # 5 N m given
    assert build_ocp(load_problem("planar3-reach"), torque=True).structure.torque
    assert not build_ocp(load_problem("planar3-reach", {"limits": {"ignore": ["effort"]}}),
                         torque=True).structure.torque                            # nothing to bound


def _weak_planar3(tmp_path) -> dict:
    """planar3 with every URDF effort limit LOW_EFFORT_NM, as a problem's robot table."""
    src = get_robot("planar3").urdf_path.read_text()
    assert src.count('effort="20"') == 3
    path = tmp_path / "planar3_weak.urdf"
    path.write_text(src.replace('effort="20"', f'effort="{LOW_EFFORT_NM:g}"'))
    return {"urdf": str(path), "root": "planar", "ee_frame": "ee"}


def test_a_solution_over_the_urdf_limit_is_re_solved_within_it(tmp_path):
    base = load_problem("planar3-edm").to_dict()
    strong = plan(base, time_budget_s=BUDGET_S)
    assert strong.solved, strong.error
    weak = plan({**base, "robot": _weak_planar3(tmp_path)}, time_budget_s=BUDGET_S)
    assert weak.solved, weak.error
    before = weak.extra["torque_resolve"]["peak_torque_ratio_before"]
    m = weak.metrics
    print(f"\nplanar3-edm, URDF effort {LOW_EFFORT_NM:g} N m: first solution {before:.2f} x the limit; "
          f"re-solved peak {m['peak_torque_nm']:.3g} N m ({m['peak_torque_ratio']:.3f} of the limit), fuel "
          f"{m['fuel']:.4g} (with 20 N m: {strong.metrics['fuel']:.4g}, peak {strong.metrics['peak_torque_nm']:.3g} N m)")
    assert before > 1.0 and "torque_resolve" not in strong.extra
    assert strong.metrics["peak_torque_nm"] > LOW_EFFORT_NM
    assert m["peak_torque_ratio"] <= 1.0 - TORQUE_HEADROOM + TORQUE_REL_TOL
    assert m["fuel"] >= strong.metrics["fuel"]             # the limit costs fuel
    assert [a["kind"] for a in weak.extra["attempts"] if a.get("kind") == "torque"] == ["torque"]


def test_spatial7_torque_rows_are_the_knot_torques():
    """The NLP's torque rows on spatial7 (``Blocks.torque_ff``, the base inertia inverted through
    the CM, no mass matrix) are pinocchio's knot torques of the same point, interval by interval
    (left and right knot)."""
    ocp = build_ocp(load_problem("spatial7-reach"), sigma=False, torque=True)
    tr = gauss.transcribe(ocp.structure, get_blocks(ocp.robot))
    rng = np.random.default_rng(12)
    sol = _sol(ocp.robot, rng, N=ocp.structure.N)
    x = tr.pack({**sol, "T": [2.5], "att": np.tile([0.0, 0.0, 0.0, 1.0], (ocp.structure.N + 1, 1))})
    g = np.asarray(ca.Function("g", [tr.x, tr.p], [tr.g])(x, ocp.p)).ravel()
    rows = g[tr.gidx["torque"]].reshape(2 * ocp.structure.N, ocp.robot.n)
    want = knot_torques(ocp, tr.unpack(x))
    assert np.abs(want).max() > 1.0
    assert np.allclose(rows, want, atol=ROWS_TOL, rtol=0), np.abs(rows - want).max()
