"""Virtual Manipulator (eqs. 1-5) against pinocchio and the free-floating simulation."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.model import simulate
from ffplan.planner.errors import RobotError
from ffplan.planner.model.robot import get_robot, load_robot
from ffplan.planner.analysis.vm import VirtualManipulator

TOL_KIN = 1e-12     # VM end point vs pinocchio forward kinematics + CM, same configuration [m]
TOL_VM = 1e-9       # VM end point (VG = CM at t = 0) vs simulated free-floating end effector [m]
SUBSTEPS = 160      # RK4 steps per knot interval of simulate.free_floating (CM drift ~1e-10 m)


def _att(robot, base):
    base = np.atleast_2d(base)
    return base[:, 2] if robot.planar else base[:, 3:7]


@pytest.mark.parametrize("name", ["planar2", "planar3", "spatial6", "spatial7"])
def test_vm_end_point_is_the_end_effector(name):
    r = get_robot(name)
    rng = np.random.default_rng(7)
    for _ in range(20):
        base, q = r.random_base(rng), r.random_q(rng)
        vm = VirtualManipulator.from_robot(r, base0=base, q0=q)
        assert np.allclose(vm.vg, r.com(base, q), atol=1e-14)
        err = np.abs(vm.end_point(_att(r, base)[0], q) - r.ee_position(base, q)).max()
        assert err < TOL_KIN
        assert abs(float(vm.radius(q)) - mo.ee_cm_distance(r, q)) < TOL_KIN
        assert np.abs(vm.fixed_base_end_point(base, q) - r.ee_position(base, q)).max() < TOL_KIN
    # batch evaluation equals one-by-one
    Q = np.array([r.random_q(rng) for _ in range(5)])
    B = np.array([r.random_base(rng) for _ in range(5)])
    pts = vm.end_point(_att(r, B), Q)
    assert pts.shape == (5, r.ee_dim)
    for k in range(5):
        assert np.allclose(pts[k], vm.end_point(_att(r, B[k])[0], Q[k]), atol=1e-15)


@pytest.mark.parametrize("name", ["planar3", "spatial6"])
def test_vm_follows_free_floating_motion(name):
    """Along random joint trajectories, the VM end point with the VG fixed at the CM of t = 0 and
    the simulated base attitude equals the simulated end effector."""
    r = get_robot(name)
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(2):
        N = 5
        t = np.linspace(0.0, 2.0, N + 1)
        q = np.array([r.random_q(rng, margin=0.3) for _ in range(N + 1)])
        qd = rng.uniform(-0.5, 0.5, (N + 1, r.n))
        qd[0] = qd[-1] = 0.0
        base0 = r.random_base(rng)
        res = simulate.free_floating(r, t, q, qd, base0, substeps=SUBSTEPS)
        vm = VirtualManipulator.from_robot(r, base0=base0, q0=q[0])
        err = np.abs(vm.end_point(_att(r, res.base), res.q) - res.ee).max()
        moved = np.abs(res.ee - res.ee[0]).max()
        worst = max(worst, err)
        assert moved > 0.05            # a real motion, with the base turning
        assert r.planar is False or abs(res.base[-1, 2] - base0[2]) > 1e-3
        assert err < TOL_VM
    print(f"\n{name}: max |VM end point - free-floating end effector| = {worst:.2e} m")


def test_vm_link_vectors_planar2():
    """Eqs. 1-3 by hand for planar2 (masses 20, 4, 4 kg; CMs at mid-link; arm at 0.5 m)."""
    vm = VirtualManipulator.from_robot(get_robot("planar2"))
    M = 28.0
    r1, r2, r3 = 20 / M, 24 / M, 1.0
    expect = np.array([r1 * 0.5, r1 * 0.5 + r2 * 0.5, r2 * 0.5 + r3 * 0.5])
    assert np.allclose(vm.V[:, 0], expect, atol=1e-12)
    assert np.allclose(vm.V[:, 1:], 0.0)
    assert np.allclose(vm.mass_ratio, [r1, r2, r3])
    assert np.allclose(vm.D[0], vm.V[0]) and np.allclose(vm.V[1], vm.H[0] + vm.D[1])


def test_vm_prismatic_joint(tmp_path):
    """A prismatic joint slides the VM by the mass ratio of the bodies before it (eq. 5)."""
    src = get_robot("planar2").urdf_path.read_text()
    a = src.index('<joint name="joint2"')
    b = src.index("</joint>", a) + len("</joint>")
    joint = ('<joint name="joint2" type="prismatic"><parent link="link1"/><child link="link2"/>'
             '<origin xyz="1 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>'
             '<limit lower="-0.3" upper="0.5" effort="20" velocity="1"/></joint>')
    path = tmp_path / "planar2_prismatic.urdf"
    path.write_text(src[:a] + joint + src[b:])
    r = load_robot(path, "planar", "ee")
    vm = VirtualManipulator.from_robot(r)
    assert vm.joint_kind == ["revolute", "prismatic"]
    assert abs(vm.prismatic_ratio[1] - 24 / 28) < 1e-12
    rng = np.random.default_rng(3)
    for _ in range(20):
        base, q = r.random_base(rng), r.random_q(rng, margin=0.0)
        vm0 = VirtualManipulator.from_robot(r, base0=base, q0=q)
        assert np.abs(vm0.end_point(base[2], q) - r.ee_position(base, q)).max() < TOL_KIN
        assert np.abs(vm0.fixed_base_end_point(base, q) - r.ee_position(base, q)).max() < TOL_KIN


def test_vm_bad_input():
    vm = VirtualManipulator.from_robot(get_robot("planar3"))
    with pytest.raises(RobotError):
        vm.end_point(0.0, np.zeros(2))
    with pytest.raises(RobotError):
        VirtualManipulator.from_robot(get_robot("planar3"), vg=[1.0])
