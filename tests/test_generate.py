"""ffplan.planner.batch.generate: random reachable goals and grids.

Ground truth for "reachable": pinocchio, through ffplan.planner.model.simulate.free_floating (zero-momentum
base motion, RK4) -- the sampled goal must be where the arm's end effector is, relative to the
fixed system CM, once the base attitude is back at its start value.
"""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.analysis.piw import planning_piw
from ffplan.planner.batch.generate import grid_cases, random_cases
from ffplan.planner.errors import FFPlanError, InvalidRequestError, ProblemError
from ffplan.planner.model import simulate
from ffplan.planner.model.robot import get_robot
from ffplan.planner.problem.loading import load_problem

TOL_SIM = 1e-6      # [m] RK4 free-floating replay vs the VM/CM relation
TOL_FK = 1e-12      # [m] pure kinematics (same formula, other frame)
SEED = 7


# ------------------------------------------------------------------------------------------------
# random cases
# ------------------------------------------------------------------------------------------------
def _final_state(robot, base0, q0, q1, T=2.0, N=20):
    """Free-floating straight joint motion q0 -> q1 (half-sine rate), replayed with pinocchio."""
    t = np.linspace(0.0, T, N + 1)
    s = 0.5 - 0.5 * np.cos(np.pi * t / T)
    sd = 0.5 * np.pi / T * np.sin(np.pi * t / T)
    q = q0 + np.outer(s, q1 - q0)
    qd = np.outer(sd, q1 - q0)
    sim = simulate.free_floating(robot, t, q, qd, base0, substeps=40)
    return sim.base[-1], sim.ee[-1], sim.com[-1]


def test_random_goals_are_reached_with_the_base_attitude_restored_planar():
    prob = load_problem("planar3-reach")
    robot = prob.robot_model()
    base0, q0 = np.asarray(prob.start.base), np.asarray(prob.start.q)
    c0 = robot.com(base0, q0)[:2]
    cases = random_cases("planar3-reach", 6, SEED)
    assert len(cases) == 6 and len({c.id for c in cases}) == 6
    for c in cases:
        goal = np.asarray(c.overrides["goal"]["ee_position"])
        q1 = np.asarray(c.meta["q_sample"])
        assert np.all(q1 >= robot.lower) and np.all(q1 <= robot.upper)
        baseT, eeT, comT = _final_state(robot, base0, q0, q1)
        assert np.linalg.norm(comT[:2] - c0) < TOL_SIM             # momentum conservation: CM fixed
        dth = base0[2] - baseT[2]                                  # rotate the base back to theta0
        Rm = np.array([[np.cos(dth), -np.sin(dth)], [np.sin(dth), np.cos(dth)]])
        assert np.linalg.norm(c0 + Rm @ (eeT - c0) - goal) < TOL_SIM
        assert abs(np.linalg.norm(goal - c0) - c.meta["radius_m"]) < TOL_FK
        load_problem("planar3-reach", c.overrides)                  # every goal validates


def test_random_goals_spatial_free_floating():
    prob = load_problem("spatial6-reach")
    robot = prob.robot_model()
    base0, q0 = np.asarray(prob.start.base), np.asarray(prob.start.q)
    c0 = robot.com(base0, q0)
    cases = random_cases("spatial6-reach", 2, SEED)
    for c in cases:
        goal = np.asarray(c.overrides["goal"]["ee_position"])
        assert goal.shape == (3,)
        baseT, eeT, comT = _final_state(robot, base0, q0, np.asarray(c.meta["q_sample"]))
        assert np.linalg.norm(comT - c0) < TOL_SIM
        R0, RT = robot.base_rotation(base0), robot.base_rotation(baseT)
        assert np.linalg.norm(c0 + R0 @ RT.T @ (eeT - c0) - goal) < TOL_SIM


def test_random_goals_free_flying_hold_the_base():
    prob = load_problem("planar3-edm")
    assert prob.mode == "free-flying"
    robot = prob.robot_model()
    base0 = np.asarray(prob.start.base)
    for c in random_cases("planar3-edm", 4, SEED):
        goal = np.asarray(c.overrides["goal"]["ee_position"])
        assert np.linalg.norm(robot.ee_position(base0, np.asarray(c.meta["q_sample"])) - goal) < TOL_FK


def test_random_cases_seeded_and_min_distance():
    a = random_cases("planar3-reach", 8, 1)
    b = random_cases("planar3-reach", 8, 1)
    c = random_cases("planar3-reach", 8, 2)
    assert [x.id for x in a] == [x.id for x in b]
    assert not set(x.id for x in a) & set(x.id for x in c)
    prob = load_problem("planar3-reach")
    robot = prob.robot_model()
    p0 = robot.ee_position(prob.start.base, prob.start.q)
    far = random_cases("planar3-reach", 10, 3, min_distance=0.8)
    assert all(np.linalg.norm(np.asarray(x.overrides["goal"]["ee_position"]) - p0) >= 0.8 for x in far)
    for bad in (0, -3, 2.5, True):
        with pytest.raises(InvalidRequestError):
            random_cases("planar3-reach", bad, 1)
    with pytest.raises(FFPlanError) as ei:
        random_cases("planar3-nope", 2, 1)
    assert ei.value.code == "UNKNOWN_PROBLEM"


def test_random_cases_in_piw():
    prob = load_problem("planar3-reach")
    robot = prob.robot_model()
    c0 = robot.com(prob.start.base, prob.start.q)
    ws = planning_piw(robot, prob.limits.joint)                # the PIW the seeds and the OCP use
    inside = random_cases("planar3-reach", 10, SEED, in_piw=True)
    for c in inside:
        R = np.linalg.norm(np.asarray(c.overrides["goal"]["ee_position"]) - c0[:2])
        assert any(lo <= R <= hi for lo, hi in ws.piw_intervals), R      # radius in a PIW interval
        assert c.meta["in_piw"] is True
    plain = random_cases("planar3-reach", 30, SEED)
    outside = [c for c in plain if not ws.in_piw(c.overrides["goal"]["ee_position"], com=c0)]
    assert outside, "the PIW filter must reject some of the unfiltered goals"


def test_grid_product_and_errors():
    cs = grid_cases("planar3-reach", ["goal.ee_position", "horizon.duration"],
                      [[[0.5, 0.3], [0.6, 0.3], [0.6, 0.4]], [2.0, 3.0]])
    assert len(cs) == 6 and len({c.id for c in cs}) == 6
    assert cs[0].overrides == {"goal": {"ee_position": [0.5, 0.3]}, "horizon": {"duration": 2.0}}
    assert cs[1].overrides == {"goal": {"ee_position": [0.5, 0.3]}, "horizon": {"duration": 3.0}}
    assert cs[5].overrides["goal"]["ee_position"] == [0.6, 0.4]
    one = grid_cases("planar3-reach", "goal.ee_position", [[0.5, 0.3]], base_overrides={"horizon": {"intervals": 30}})
    assert one[0].overrides == {"horizon": {"intervals": 30}, "goal": {"ee_position": [0.5, 0.3]}}
    with pytest.raises(ProblemError) as ei:
        grid_cases("planar3-reach", "goal.ee_position", [[0.5, 0.3], [0.5, 0.3, 0.1]])
    assert ei.value.field == "goal.ee_position" and "grid value" in str(ei.value)
    with pytest.raises(InvalidRequestError):
        grid_cases("planar3-reach", "goal.ee_position", [])
    with pytest.raises(InvalidRequestError):
        grid_cases("planar3-reach", "goal..x", [1])
    with pytest.raises(InvalidRequestError):
        grid_cases("planar3-reach", ["a.b", "c.d"], [[1]])


def test_get_robot_matches_problem_robot():
    # random_cases uses the problem's robot; the shipped planar3 robot is that robot
    assert load_problem("planar3-reach").robot_model() is get_robot("planar3")
