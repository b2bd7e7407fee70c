"""ffplan.planner.problem.spec: the problem's dataclasses (structure key, obstacle distances,
read-only arrays, robots from their spec)."""
from __future__ import annotations

import pickle
import threading

import numpy as np
import pytest

from ffplan.planner.model.robot import get_robot
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.problem.spec import Obstacle, readonly, robot_from_spec


def test_structure_key_separates_shape_from_values():
    p = load_problem("planar3-reach")
    same = load_problem("planar3-reach", {"goal": {"ee_position": [0.3, 0.4]},
                                          "start": {"q": [1.1, 1.7, 1.3]}})
    assert same.structure_key() == p.structure_key()
    for over in ({"horizon": {"intervals": 30}}, {"objective": {"type": "attitude"}},
                 {"limits": {"torque": 5.0}},
                 {"obstacles": [{"type": "sphere", "center": [1.5, 1.5], "radius": 0.1}]}):
        assert load_problem("planar3-reach", over).structure_key() != p.structure_key(), over


def test_obstacle_signed_distance():
    s = Obstacle("sphere", readonly([1.0, 0.0]), radius=0.5)
    assert s.distance([2.0, 0.0]) == pytest.approx(0.5) and s.distance([1.0, 0.0]) == pytest.approx(-0.5)
    b = Obstacle("box", readonly([0.0, 0.0]), half_extents=readonly([1.0, 0.5]))
    assert b.distance([0.0, 0.0]) == pytest.approx(-0.5)          # inside: to the nearest face
    assert b.distance([4.0, 4.5]) == pytest.approx(5.0)           # outside: to the corner (3, 4)
    assert b.to_dict() == {"type": "box", "center": [0.0, 0.0], "half_extents": [1.0, 0.5]}


def test_arrays_are_read_only_and_robots_cached():
    p = load_problem("planar3-reach")
    with pytest.raises(ValueError):
        p.start.q[0] = 0.0
    assert robot_from_spec("planar3") is get_robot("planar3") is p.robot_model()
    table = {"urdf": "problems/robots/planar3.urdf", "root": "planar", "ee_frame": "ee"}
    assert robot_from_spec(table) is robot_from_spec(dict(table))
    assert np.allclose(p.t_knots(), np.linspace(0, p.horizon.duration, p.horizon.intervals + 1))
    assert p.horizon.dt == pytest.approx(p.horizon.duration / p.horizon.intervals)


def test_memo_computes_once_per_owner_and_is_not_pickled():
    """Problem.memo: one computation per name and owner (another owner computes again); a
    pickled problem (the entries hold a lock here) leaves its entries behind and equals the
    original."""
    p = load_problem("planar3-reach")
    calls = []
    owner, other = threading.Lock(), threading.Lock()       # unpicklable, as a cache is
    for o in (owner, owner, other):
        assert p.memo("x", o, lambda: calls.append(o) or len(calls)) == (1 if o is owner else 2)
    assert calls == [owner, other]
    q = pickle.loads(pickle.dumps(p))
    assert q.to_dict() == p.to_dict()
    assert q.memo("x", owner, lambda: "again") == "again"
