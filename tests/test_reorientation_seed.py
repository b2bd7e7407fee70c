"""The reorientation seed (ffplan.planner.planning.reorientation_seed): goals outside the start's
PIW interval reached by joint-space loops that turn the base (paper Fig. 14)."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import get_robot
from ffplan.planner.planning.ompl_seed import ompl_seed
from ffplan.planner.planning.reorientation_seed import attitude_change, densify, loop
from ffplan.planner.planning.seed import straight_seed
from ffplan.planner.planning.seed_trajectory import SeedError
from ffplan.planner.problem.loading import load_problem
from seed_util import TOL_SEED_EE_M, verify


def test_goal_outside_piw_gets_reorientation_seed():
    """planar2-pdw: the goal is in the PDW and, with the base at its start attitude, out of the
    joint limits; the seed turns the base first with joint-space loops (paper Fig. 14)."""
    p = load_problem("planar2-pdw")
    with pytest.raises(SeedError):
        straight_seed(p)                 # no IK solution at the start attitude
    s = ompl_seed(p)
    assert s.status == "ok" and "reorientation" in s.planner_name and s.checks["loops"] >= 1
    err = verify(p, s, piw=False)
    dth = s.base[-1, 2] - p.start.base[2]
    print(f"planar2-pdw: {s.checks['loops']} loop(s) of {s.checks['loop_radius_rad']:.3f} rad, "
          f"base turned {dth:.3f} rad")
    assert err < TOL_SEED_EE_M and abs(dth) > 0.1


def test_loops_and_attitude_change():
    """A closed joint loop turns the base by the curl of z2 it encloses: opposite for the two
    senses, zero for a degenerate loop; densify keeps the path and bounds its steps."""
    r = get_robot("planar2")
    q0 = np.array([0.4, 1.1])
    u, w = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    L = loop(q0, u, w, 0.3, 2)
    assert L.shape == (2 * 48 + 1, 2) and np.allclose(L[0], q0) and np.allclose(L[-1], q0)
    a = attitude_change(r, loop(q0, u, w, 0.3, 1))
    b = attitude_change(r, loop(q0, u, -w, 0.3, 1))
    assert abs(a) > 1e-3 and abs(a + b) < 1e-9
    assert attitude_change(r, loop(q0, u, w, 0.0, 1)) == 0.0
    P = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    D = densify(P, 0.1)
    assert np.allclose(D[0], P[0]) and np.allclose(D[-1], P[-1])
    assert np.max(np.linalg.norm(np.diff(D, axis=0), axis=1)) <= 0.1 + 1e-12
    # the base turn of a straight segment agrees with z2 integrated by the fine midpoint rule
    seg = np.array([q0, q0 + [0.2, -0.1]])
    fine = densify(seg, 1e-3)
    assert abs(attitude_change(r, seg) - attitude_change(r, fine)) < 1e-4
    assert abs(attitude_change(r, fine) - float(mo.edm_matrix(r, q0 + [0.1, -0.05])[0] @ [0.2, -0.1])) < 1e-3
