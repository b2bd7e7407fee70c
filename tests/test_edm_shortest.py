"""The shortest path in null(z2) (ffplan.planner.baselines.edm_shortest), the EDM fallback."""
from __future__ import annotations

import numpy as np

from ffplan.planner.baselines.edm_path import edm_path
from ffplan.planner.baselines.task import task_from_problem
from ffplan.planner.baselines.time_law import half_sine
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import attitude_distance
from ffplan.planner.model.simulate import free_floating

PROBLEM = "planar3-edm"
PAPER_LIKE_GOAL = {"goal": {"ee_position": [0.69, 0.88]}}
TANGENTIAL_GOAL = {"goal": {"ee_position": [1.30, 0.90]}}
TOL_NULL = 1e-3           # |z2 qd| / |qd| between the spline's collocation points [-]
TOL_ATT = 1e-4            # free-floating attitude change of the timed path [rad]
TOL_GOAL = 1e-7           # end-effector error at the end of the path [m]


def test_shortest_path_on_the_tangential_goal():
    """The NLP finds a path from q0 to the goal locus, inside the limits, whose rates are in
    null(z2); its seeds are reported."""
    task = task_from_problem(PROBLEM, TANGENTIAL_GOAL)
    path = edm_path(task, method="shortest")
    r = task.robot
    assert path.info["method"] == "shortest" and path.info["joint_limits_ok"]
    assert any(t["ok"] for t in path.info["nlp"]) and path.info["seed"] in [t["seed"] for t in path.info["nlp"]]
    t, q, qd = half_sine(path, task.T, 100)
    assert np.linalg.norm(r.ee_local(q[-1]) - task.goal_local) < TOL_GOAL
    assert np.allclose(q[0], task.q0)
    worst = max(float(np.linalg.norm(mo.edm_matrix(r, qk) @ vk) / np.linalg.norm(vk))
                for qk, vk in zip(q[1:-1], qd[1:-1]))
    print(f"\nshortest in-null(z2) path: {path.length:.3f} rad, max |z2 qd| / |qd| {worst:.2e}")
    assert worst < TOL_NULL
    ff = free_floating(r, t, q, qd, task.base0, substeps=20)
    assert max(attitude_distance(r, b, task.base0) for b in ff.base) < TOL_ATT
