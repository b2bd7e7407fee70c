"""ffplan.planner.viz.scene: the robot's shapes from its model, obstacles, frame times."""
from __future__ import annotations

import numpy as np
import pytest

from plan_util import make_plan

from ffplan.planner.errors import InvalidRequestError, UnknownProblemError
from ffplan.planner.model.robot import get_robot, load_robot
from ffplan.planner.viz import scene

URDF_WITH_BOX = """<?xml version="1.0"?>
<robot name="boxed">
  <link name="base">
    <inertial><origin xyz="0 0 0"/><mass value="10"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <visual><geometry><sphere radius="9"/></geometry></visual>
    <collision><origin xyz="0.1 0 0" rpy="0 0 0.5"/><geometry><box size="0.4 0.6 0.2"/></geometry></collision>
  </link>
  <link name="l1">
    <inertial><origin xyz="0.25 0 0"/><mass value="1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0.3 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <link name="tip"/>
  <joint name="tip_joint" type="fixed"><parent link="l1"/><child link="tip"/><origin xyz="0.5 0 0"/></joint>
</robot>
"""


def test_base_box_from_inertia():
    box = scene.base_box(get_robot("planar3"))       # 30 kg, Ixx = Iyy = 2.525, Izz = 5 kg m^2
    assert box.source == "inertia"
    np.testing.assert_allclose(sorted(box.size), [0.1, 1.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(box.center, 0, atol=1e-12)
    box = scene.base_box(get_robot("spatial7"))
    np.testing.assert_allclose(box.size, 1.2, rtol=1e-6)


def test_base_box_from_urdf_collision_geometry(tmp_path):
    p = tmp_path / "boxed.urdf"
    p.write_text(URDF_WITH_BOX)
    robot = load_robot(p, "planar", "tip")
    box = scene.base_box(robot)
    assert box.source == "collision"                 # collision wins over visual
    np.testing.assert_allclose(box.size, [0.4, 0.6, 0.2])
    np.testing.assert_allclose(box.center, [0.1, 0, 0])
    c = box.corners()
    assert c.shape == (8, 3)
    np.testing.assert_allclose(c.mean(axis=0), box.center, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(c[7] - c[0]), np.linalg.norm([0.4, 0.6, 0.2]))


def test_link_segments_are_the_links():
    robot = get_robot("planar3")
    segs = scene.link_segments(robot)
    lengths = [np.linalg.norm(b - a) for _, a, b in segs]
    np.testing.assert_allclose(lengths, [0.8, 0.8, 0.5])
    q = np.array([0.3, -0.5, 0.9])
    base = np.array([0.2, -0.1, 0.4])
    w = scene.world_segments(robot, base, q)
    assert w.shape == (3, 2, 3)
    np.testing.assert_allclose(w[-1, 1, :2], robot.ee_position(base, q), atol=1e-12)
    np.testing.assert_allclose(w[1:, 0], w[:-1, 1], atol=1e-12)          # a chain: each starts where one ends
    np.testing.assert_allclose(scene.joint_origins(robot, base, q), w[:, 0], atol=1e-12)


def test_base_corners_move_with_the_base():
    robot = get_robot("spatial7")
    box = scene.base_box(robot)
    base = np.array([1.0, 2.0, 3.0, 0, 0, np.sin(0.25), np.cos(0.25)])
    c = scene.base_corners(robot, box, base)
    np.testing.assert_allclose(c.mean(axis=0), [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(np.ptp(c[:, 2]), 1.2, atol=1e-12)


def test_plan_obstacles_from_the_shipped_problem():
    p = make_plan(problem="planar3-obstacle")
    obs = scene.plan_obstacles(p)
    assert obs == [{"type": "sphere", "center": [0.078, 0.344], "radius": 0.06}]
    assert scene.plan_obstacles(make_plan(problem="not-a-shipped-problem")) == []
    p.extra["obstacles"] = [{"type": "box", "center": [0, 0], "half_extents": [0.1, 0.2]}]
    assert scene.plan_obstacles(p)[0]["type"] == "box"
    assert scene.plan_obstacles(make_plan(), problem="planar3-obstacle")[0]["radius"] == 0.06
    with pytest.raises(UnknownProblemError):
        scene.plan_obstacles(p, problem="no-such-problem")


@pytest.mark.parametrize("fps,ok", [(1, 1), ("25", 25), (30.0, 30), (120, 120), (0, None), (121, None),
                                    (2.5, None), ("x", None), (True, None), (None, None)])
def test_check_fps(fps, ok):
    if ok is None:
        with pytest.raises(InvalidRequestError) as e:
            scene.check_fps(fps, field="--fps")
        assert e.value.field == "--fps"
    else:
        assert scene.check_fps(fps) == ok


def test_frame_samples_real_time_last_at_the_end():
    s = scene.frame_samples(make_plan(T=2.0), 4)
    assert len(s) == 9 and s.t[-1] == 2.0
    with pytest.raises(InvalidRequestError):
        scene.frame_samples(make_plan(T=200.0, N=20), 100)


def test_scene_bounds_are_cubic():
    lo, hi = scene.scene_bounds(np.array([[0, 0], [2, 1]]), margin=0.0)
    np.testing.assert_allclose(hi - lo, [2, 2])
    np.testing.assert_allclose((lo + hi) / 2, [1, 0.5])
