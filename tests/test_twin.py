"""The CasADi twin against pinocchio (the twin's licence, docs/physics.md).

On 100 seeded random configurations (and base poses, and velocities) of every
shipped robot, each twin quantity agrees with pinocchio's numeric one.
Tolerance TOL_TWIN is on the error scaled by max(1, |reference|_max): an
absolute bound for entries of order one or smaller, a relative one for the
heavy spatial robots whose inertias reach 10^3 kg m^2.
"""
import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import get_robot
from ffplan.planner.model.twin import get_twin

TOL_TWIN = 1e-9
N_CONFIGS = 100
ROBOTS = ["planar2", "planar3", "spatial6", "spatial7"]


def scaled_err(x, ref):
    x = np.asarray(x, dtype=float).reshape(np.shape(ref))
    ref = np.asarray(ref, dtype=float)
    return float(np.abs(x - ref).max() / max(1.0, np.abs(ref).max()))


@pytest.mark.parametrize("name", ROBOTS)
def test_twin_matches_pinocchio(name):
    r = get_robot(name)
    tw = get_twin(r)
    rng = np.random.default_rng(1234)
    worst = {}
    qs = ca.SX.sym("q", r.n)
    z_centroidal = ca.Function("z_centroidal", [qs], [tw.z_centroidal(qs)])

    def check(key, x, ref):
        worst[key] = max(worst.get(key, 0.0), scaled_err(x, ref))

    for _ in range(N_CONFIGS):
        q = r.random_q(rng, margin=0.0)
        b = r.random_base(rng)
        qf = r.qfull(b, q)
        v = rng.normal(size=r.model.nv)
        a = rng.normal(size=r.model.nv)
        qd, qdd = rng.normal(size=r.n), rng.normal(size=r.n)
        check("mass matrix", tw.M(q), mo.mass_matrix(r, q, base=b))
        check("centroidal map", tw.centroidal_map(b, q), pin.computeCentroidalMap(r.model, r.data, qf))
        check("rnea", tw.rnea(b, q, v, a), pin.rnea(r.model, r.data, qf, v, a))
        pin.framesForwardKinematics(r.model, r.data, qf)
        oMf = r.data.oMf[r.ee_id]
        check("ee position", tw.ee_pos(b, q), oMf.translation[: r.ee_dim])
        check("ee rotation", tw.ee_rot(b, q), oMf.rotation)
        check("com", tw.com(b, q), pin.centerOfMass(r.model, r.data, qf))
        check("Z", tw.Z(q), mo.base_rate_map(r, q))
        check("Z from the centroidal map", z_centroidal(q), mo.base_rate_map(r, q))
        check("z2", tw.z2(q), mo.edm_matrix(r, q))
        check("J*", tw.jstar_full(b, q), mo.generalized_jacobian(r, q, base=b, rows="full"))
        check("H*", tw.hstar(q), mo.reduced_inertia(r, q))
        check("jet wrench", tw.jet_wrench(q, qd, qdd), mo.jet_wrench(r, q, qd, qdd))
    print(name, {k: f"{e:.1e}" for k, e in worst.items()})
    for key, e in worst.items():
        assert e < TOL_TWIN, f"{name}: twin {key} differs from pinocchio by {e:.2e} (scaled)"


def test_twin_is_symbolic_and_cached():
    import casadi as ca
    r = get_robot("planar3")
    tw = get_twin(r)
    assert get_twin(r) is tw
    q = ca.SX.sym("q", r.n)
    z2 = tw.z2(q)
    assert isinstance(z2, ca.SX) and z2.shape == (1, r.n)
    # derivative of the symbolic attitude rate matches a finite difference of pinocchio's z2
    qd = ca.SX.sym("qd", r.n)
    dfun = ca.Function("d", [q, qd], [ca.jacobian(z2 @ qd, q)])
    rng = np.random.default_rng(5)
    q0, qd0 = r.random_q(rng), rng.normal(size=r.n)
    eps = 1e-6
    fd = np.array([(mo.edm_matrix(r, q0 + eps * e) @ qd0 - mo.edm_matrix(r, q0 - eps * e) @ qd0)[0] / (2 * eps)
                   for e in np.eye(r.n)])
    assert np.allclose(np.asarray(dfun(q0, qd0)).ravel(), fd, atol=1e-7)


def test_unsupported_joint_is_a_typed_error(tmp_path):
    from ffplan.planner.errors import RobotError
    from ffplan.planner.model.robot import load_robot
    from ffplan.planner.model.twin import Twin
    urdf = tmp_path / "ball.urdf"
    urdf.write_text("""<?xml version="1.0"?><robot name="b">
<link name="base"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
<link name="l1"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
<joint name="j1" type="continuous"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/></joint>
</robot>""")
    r = load_robot(urdf, "planar", "l1")
    with pytest.raises(RobotError, match="not supported"):
        Twin(r)
