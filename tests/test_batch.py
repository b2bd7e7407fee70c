"""Batched pinocchio quantities (ffplan.planner.model.batch) against the per-sample functions."""
from __future__ import annotations

import threading

import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.model import batch as bt
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.geometry import arm_segments
from ffplan.planner.model.robot import get_robot, load_robot

TOL = 1e-12          # batched pinocchio calls, batched linear algebra, closed-form planar Jacobians: rounding only
FK_TOL = 1e-12       # numpy forward kinematics vs pinocchio's [m]: rounding only
TORQUE_REL_TOL = 1e-12
K = 12


@pytest.fixture(scope="module", params=["planar3", "spatial7"])
def samples(request):
    robot = get_robot(request.param)
    rng = np.random.default_rng(11)
    Q = np.array([robot.random_q(rng) for _ in range(K)])
    B = np.array([robot.random_base(rng) for _ in range(K)])
    return robot, Q, rng.normal(size=Q.shape), rng.normal(size=Q.shape), B


def test_kinematics(samples):
    robot, Q, _, _, B = samples
    np.testing.assert_allclose(bt.ee_positions(robot, B, Q),
                               [robot.ee_position(b, q) for b, q in zip(B, Q)], rtol=0, atol=TOL)
    np.testing.assert_allclose(bt.coms(robot, B, Q), [robot.com(b, q) for b, q in zip(B, Q)], rtol=0, atol=TOL)
    np.testing.assert_allclose(bt.ee_cm_vectors(robot, Q), [mo.ee_cm_vector(robot, q) for q in Q],
                               rtol=0, atol=TOL)
    P = bt.joint_origins(robot, B, Q)
    S = np.array([arm_segments(robot, b, q) for b, q in zip(B, Q)])
    np.testing.assert_allclose(P[:, :-1], S[:, :, 0], rtol=0, atol=TOL)
    np.testing.assert_allclose(P[:, 1:], S[:, :, 1], rtol=0, atol=TOL)


def test_jacobians_and_sigma(samples):
    robot, Q, QD, _, B = samples
    np.testing.assert_allclose(bt.base_rate_maps(robot, Q), [mo.base_rate_map(robot, q) for q in Q],
                               rtol=0, atol=TOL)
    np.testing.assert_allclose(bt.base_twists(robot, Q, QD),
                               [mo.base_rate_map(robot, q) @ v for q, v in zip(Q, QD)], rtol=0, atol=TOL)
    for rows in ("position", "full"):
        np.testing.assert_allclose(bt.task_jacobians(robot, Q, B, rows=rows),
                                   [mo.generalized_jacobian(robot, q, b, rows) for b, q in zip(B, Q)],
                                   rtol=0, atol=TOL)
        np.testing.assert_allclose(bt.task_jacobians(robot, Q, B, free_floating=False, rows=rows),
                                   [mo.fixed_base_jacobian(robot, q, rows, b) for b, q in zip(B, Q)],
                                   rtol=0, atol=TOL)
    for ff in (True, False):
        np.testing.assert_allclose(bt.sigma_mins(robot, Q, free_floating=ff),
                                   [mo.sigma_min(robot, q, free_floating=ff) for q in Q], rtol=0, atol=TOL)


def test_sigma_and_ee_cm_in_one_pass(samples, monkeypatch):
    """The seed check's one pass gives the per-sample functions' sigma_min and p_E - c, the
    same p_E - c, to the bit, as ee_cm_vectors, and keeps its sigma_min for sigma_mins."""
    robot, Q, _, _, _ = samples
    computed = []
    compute = bt._sigma_mins
    monkeypatch.setattr(bt, "_sigma_mins", lambda *a: computed.append(1) or compute(*a))
    for ff, shift in ((True, 0.013), (False, 0.017)):      # samples asked for by no other test
        Qs = Q + shift
        sig, v = bt.sigma_mins_and_ee_cm(robot, Qs, free_floating=ff)
        np.testing.assert_allclose(sig, [mo.sigma_min(robot, q, free_floating=ff) for q in Qs],
                                   rtol=0, atol=TOL)
        np.testing.assert_allclose(v, [mo.ee_cm_vector(robot, q) for q in Qs], rtol=0, atol=TOL)
        np.testing.assert_array_equal(v, bt.ee_cm_vectors(robot, Qs))
        np.testing.assert_array_equal(bt.sigma_mins(robot, Qs.copy(), free_floating=ff), sig)
    assert not computed                                     # both served from the memo
    np.testing.assert_allclose(bt.sigma_mins(robot, Q + 0.013, free_floating=False),
                               [mo.sigma_min(robot, q, free_floating=False) for q in Q + 0.013],
                               rtol=0, atol=TOL)
    assert len(computed) == 1                               # the other mode is computed


def test_reduced_torques(samples):
    robot, Q, QD, QDD, _ = samples
    ref = np.array([mo.reduced_inertia(robot, q) @ a + mo.reduced_bias(robot, q, v)
                    for q, v, a in zip(Q, QD, QDD)])
    got = bt.reduced_torques(robot, Q, QD, QDD)
    assert np.abs(got - ref).max() <= TORQUE_REL_TOL * np.abs(ref).max()


def test_reduced_torques_of_shared_states(samples):
    """Rows taken at given samples (``at``: the knots two intervals share) are, to the bit,
    the torques of those states repeated, and pinocchio's per-sample torques to rounding."""
    robot, Q, QD, QDD, _ = samples
    at = np.array([0, 1, 1, 2, 2, 5, 5, K - 1])
    A = np.random.default_rng(3).normal(size=(len(at), robot.n))
    got = bt.reduced_torques(robot, Q, QD, A, at=at)
    assert got.shape == (len(at), robot.n)
    np.testing.assert_array_equal(got, bt.reduced_torques(robot, Q[at], QD[at], A))
    ref = np.array([mo.reduced_inertia(robot, Q[k]) @ a + mo.reduced_bias(robot, Q[k], QD[k])
                    for k, a in zip(at, A)])
    assert np.abs(got - ref).max() <= TORQUE_REL_TOL * np.abs(ref).max()


def test_base_frame_points_are_pinocchios_forward_kinematics(samples):
    robot, Q, _, _, _ = samples
    S = np.array([arm_segments(robot, robot.identity_base(), q, full=True) for q in Q])
    P = bt.base_frame_points(robot, Q)
    assert P.shape == (K, robot.n + 1, 3)
    np.testing.assert_allclose(P[:, :-1], S[:, :, 0], rtol=0, atol=FK_TOL)
    np.testing.assert_allclose(P[:, 1:], S[:, :, 1], rtol=0, atol=FK_TOL)


def test_base_frame_points_of_a_prismatic_joint(tmp_path):
    """planar3 with its last joint sliding along its link: the numpy kinematics' other branch."""
    src = get_robot("planar3").urdf_path.read_text()
    j3 = src[src.index('<joint name="joint3"'):]
    j3 = j3[: j3.index("</joint>")]
    new = j3.replace('type="revolute"', 'type="prismatic"').replace('<axis xyz="0 0 1"/>', '<axis xyz="1 0 0"/>')
    new = new.replace('lower="-2.96706" upper="2.96706"', 'lower="-0.3" upper="0.3"')
    assert new.count("prismatic") == 1 and 'xyz="1 0 0"' in new
    path = tmp_path / "planar3_prismatic.urdf"
    path.write_text(src.replace(j3, new))
    robot = load_robot(path, "planar", "ee", name="planar3_prismatic")
    Q = np.array([robot.random_q(np.random.default_rng(k)) for k in range(K)])
    np.testing.assert_allclose(bt.base_frame_points(robot, Q), bt.joint_origins(robot, None, Q, full=True),
                               rtol=0, atol=FK_TOL)
    assert bt._planar_arm(robot) is None                  # its Jacobians: pinocchio per sample
    for rows in ("position", "full"):
        np.testing.assert_allclose(bt.task_jacobians(robot, Q, rows=rows),
                                   [mo.generalized_jacobian(robot, q, None, rows) for q in Q], rtol=0, atol=TOL)


PLANAR_VARIANTS = {      # planar3's joint2 / joint3 lines replaced: (old, new, closed form served)
    "mirrored": ([('<origin xyz="0.8 0 0" rpy="0 0 0"/>', '<origin xyz="0.8 0 0" rpy="3.141592653589793 0 0"/>')], False),
    "yawed, offset, about -z": ([('<origin xyz="0.8 0 0" rpy="0 0 0"/>', '<origin xyz="0.8 0.1 0" rpy="0 0 0.4"/>'),
                                 ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 -1"/>')], True),
}


@pytest.mark.parametrize("variant", sorted(PLANAR_VARIANTS))
def test_planar_variants_are_pinocchios_or_left_to_it(variant, tmp_path):
    """planar3 with joint2 placed mirrored (its frame turned by pi about x: the closed form,
    which follows turns about +z, must not serve it) or turned about z, offset in y and turning
    about -z (served): J*, J_q and p_E - c equal pinocchio's per-sample functions either way."""
    src = get_robot("planar3").urdf_path.read_text()
    j2 = src[src.index('<joint name="joint2"'):]
    j2 = j2[: j2.index("</joint>")]
    edits, served = PLANAR_VARIANTS[variant]
    new = j2
    for old, rep in edits:
        assert new.count(old) == 1
        new = new.replace(old, rep)
    path = tmp_path / "planar3_variant.urdf"
    path.write_text(src.replace(j2, new))
    robot = load_robot(path, "planar", "ee", name="planar3_variant")
    assert (bt._planar_arm(robot) is not None) == served
    Q = np.array([robot.random_q(np.random.default_rng(k)) for k in range(K)])
    for rows in ("position", "full"):
        np.testing.assert_allclose(bt.task_jacobians(robot, Q, rows=rows),
                                   [mo.generalized_jacobian(robot, q, None, rows) for q in Q], rtol=0, atol=TOL)
        np.testing.assert_allclose(bt.task_jacobians(robot, Q, free_floating=False, rows=rows),
                                   [mo.fixed_base_jacobian(robot, q, rows) for q in Q], rtol=0, atol=TOL)
    _, v = bt.sigma_mins_and_ee_cm(robot, Q)
    np.testing.assert_allclose(v, [mo.ee_cm_vector(robot, q) for q in Q], rtol=0, atol=TOL)


@pytest.mark.parametrize("name", ["planar2", "planar3", "spatial7"])
def test_jacobians_at_the_origin_are_pinocchios(name):
    """With the base at the origin the planar robots' frame Jacobians and p_E - c are in closed
    form (all samples at once); J*, J_q, p_E - c and sigma_min equal the per-sample pinocchio
    functions' to rounding, for both row sets; spatial7 takes pinocchio per sample."""
    robot = get_robot(name)
    assert (bt._planar_arm(robot) is not None) == robot.planar
    rng = np.random.default_rng(17)
    Q = np.array([robot.random_q(rng) for _ in range(K)])
    for rows in ("position", "full"):
        np.testing.assert_allclose(bt.task_jacobians(robot, Q, rows=rows),
                                   [mo.generalized_jacobian(robot, q, None, rows) for q in Q], rtol=0, atol=TOL)
        np.testing.assert_allclose(bt.task_jacobians(robot, Q, free_floating=False, rows=rows),
                                   [mo.fixed_base_jacobian(robot, q, rows) for q in Q], rtol=0, atol=TOL)
        for ff in (True, False):
            np.testing.assert_allclose(bt.sigma_mins(robot, Q + 0.0, free_floating=ff, rows=rows),
                                       [mo.sigma_min(robot, q, free_floating=ff, rows=rows) for q in Q],
                                       rtol=0, atol=TOL)
    sig, v = bt.sigma_mins_and_ee_cm(robot, Q + 0.001)
    np.testing.assert_allclose(v, [mo.ee_cm_vector(robot, q) for q in Q + 0.001], rtol=0, atol=TOL)
    np.testing.assert_allclose(sig, [mo.sigma_min(robot, q) for q in Q + 0.001], rtol=0, atol=TOL)


def test_the_kept_mass_blocks_follow_the_samples(samples):
    """The memo of the crba passes (per robot) serves a second call at the same samples and
    never a call at other samples (one entry moved, or fewer)."""
    robot, Q, _, _, _ = samples
    first = bt.base_rate_maps(robot, Q)
    assert bt.base_rate_maps(robot, Q.copy()) is first          # same samples: one crba pass
    Q2 = Q.copy()
    Q2[0, 0] += 0.3                                              # moved in place
    np.testing.assert_allclose(bt.base_rate_maps(robot, Q2), [mo.base_rate_map(robot, q) for q in Q2],
                               rtol=0, atol=TOL)
    np.testing.assert_allclose(bt.base_rate_maps(robot, Q[:5]), [mo.base_rate_map(robot, q) for q in Q[:5]],
                               rtol=0, atol=TOL)
    assert not first.flags.writeable


def test_the_memo_keeps_the_last_few_passes(samples):
    """:data:`~ffplan.planner.model.batch.BLOCK_CACHE` passes are kept per robot: the first
    samples are still served after other ones, and dropped after that many more."""
    robot, Q, _, _, _ = samples
    first = bt.base_rate_maps(robot, Q)
    for k in range(bt.BLOCK_CACHE - 1):
        bt.base_rate_maps(robot, Q[: k + 2])
    assert bt.base_rate_maps(robot, Q) is first
    for k in range(bt.BLOCK_CACHE):
        bt.base_rate_maps(robot, Q[: k + 2] + 0.01)
    again = bt.base_rate_maps(robot, Q)
    assert again is not first
    np.testing.assert_array_equal(again, first)


def test_a_kept_sigma_is_served_only_at_the_same_samples_and_mode(samples, monkeypatch):
    """sigma_mins keeps its last results under the samples' exact bytes and the mode: the same
    samples again (another array) give the same values, as a copy the caller may change, without
    computing; samples moved by one bit, another mode or other rows are computed (pinocchio per
    sample)."""
    robot, Q, _, _, _ = samples
    computed = []
    compute = bt._sigma_mins
    monkeypatch.setattr(bt, "_sigma_mins", lambda *a: computed.append(1) or compute(*a))
    first = bt.sigma_mins(robot, Q + 0.0)
    assert len(computed) <= 1                                    # an earlier test may have asked
    computed.clear()
    again = bt.sigma_mins(robot, Q.copy())
    np.testing.assert_array_equal(again, first)
    again[:] = -1.0                                              # the caller's copy
    np.testing.assert_array_equal(bt.sigma_mins(robot, Q), first)
    assert not computed
    Q2 = Q.copy()
    Q2[3, 1] = np.nextafter(Q2[3, 1], np.inf)                    # one bit off
    moved = bt.sigma_mins(robot, Q2)
    assert len(computed) == 1
    np.testing.assert_allclose(moved, [mo.sigma_min(robot, q) for q in Q2], rtol=0, atol=TOL)
    Q2[3, 1] += 0.4                                              # moved in place: not the kept array
    np.testing.assert_allclose(bt.sigma_mins(robot, Q2), [mo.sigma_min(robot, q) for q in Q2],
                               rtol=0, atol=TOL)
    Q3 = Q + 0.02                                                # asked for by no other test
    bt.sigma_mins(robot, Q3)
    other = "position" if mo.singularity_rows(robot) == "full" else "full"
    np.testing.assert_allclose(bt.sigma_mins(robot, Q3, free_floating=False),
                               [mo.sigma_min(robot, q, free_floating=False) for q in Q3], rtol=0, atol=TOL)
    np.testing.assert_allclose(bt.sigma_mins(robot, Q3, rows=other),
                               [mo.sigma_min(robot, q, rows=other) for q in Q3], rtol=0, atol=TOL)
    assert len(computed) == 5
    for k in range(bt.SIGMA_CACHE):                              # pushed out by as many others
        bt.sigma_mins(robot, Q[: k + 2] + 0.01)
    computed.clear()
    np.testing.assert_array_equal(bt.sigma_mins(robot, Q), first)
    assert len(computed) == 1


def test_sigma_of_a_sample_does_not_depend_on_the_batch(samples):
    """The plan's metrics take sigma_min at the knots from the dense samples (every P-th one):
    a sample's value is the same, to the bit, computed alone, in a subset or in the whole batch."""
    robot, Q, _, _, _ = samples
    for ff in (True, False):
        whole = bt.sigma_mins(robot, Q, free_floating=ff)
        np.testing.assert_array_equal(bt.sigma_mins(robot, Q[::3] + 0.0, free_floating=ff), whole[::3])
        np.testing.assert_array_equal(bt.sigma_mins(robot, Q[5:6] + 0.0, free_floating=ff), whole[5:6])


SINGULAR_TOL = 1e-12   # sigma_min at an exactly singular configuration, batched vs the SVD [m/rad]


@pytest.mark.parametrize("name", ["planar3", "spatial7"])
def test_sigma_at_singular_configurations_and_with_more_rows_than_joints(name):
    """Where J* loses rank (the arm straight: planar3 at q = 0; spatial7's elbow straight) the
    eigenvalue route would be off by ~1e-8; the batched sigma_min still equals the SVD's there,
    and a Jacobian with more rows than joints (planar2's full rows) is not reported singular."""
    robot = get_robot(name)
    rng = np.random.default_rng(5)
    Q = np.array([robot.random_q(rng) for _ in range(4)])
    Q[0] = 0.0
    Q[1, 3 if robot.n > 3 else 0] = 0.0
    ref = [mo.sigma_min(robot, q) for q in Q]
    assert min(ref) < 1e-6                                     # a singular sample is in the set
    np.testing.assert_allclose(bt.sigma_mins(robot, Q), ref, rtol=0, atol=SINGULAR_TOL)
    two = get_robot("planar2")
    Q2 = np.array([two.random_q(rng) for _ in range(5)])
    got = bt.sigma_mins(two, Q2, rows="full")
    np.testing.assert_allclose(got, [mo.sigma_min(two, q, rows="full") for q in Q2], rtol=0, atol=TOL)
    assert got.min() > 1e-3


def test_inverse_dynamics_is_pinocchios_rnea(samples):
    """The batched RNEA is pinocchio's per-sample rnea to rounding, at random accelerations."""
    robot, Q, QD, QDD, B = samples
    QF = bt.qfull_batch(robot, B, Q)
    rng = np.random.default_rng(6)
    V = np.concatenate([rng.normal(size=(K, robot.nb)), QD], axis=1)
    A = np.concatenate([rng.normal(size=(K, robot.nb)), QDD], axis=1)
    ref = np.array([pin.rnea(robot.model, robot.data, qf, v, a) for qf, v, a in zip(QF, V, A)])
    got = bt.inverse_dynamics(robot, QF, V, A)
    assert got.shape == (K, robot.model.nv)
    assert np.abs(got - ref).max() <= TORQUE_REL_TOL * np.abs(ref).max()
    assert bt.inverse_dynamics(robot, QF[:0], V[:0], A[:0]).shape == (0, robot.model.nv)


def test_the_planar_base_solve_is_lapacks_and_refuses_a_singular_block():
    """The 3 x 3 base blocks are solved by their adjugate: LAPACK's solution to rounding on
    random blocks; a singular block is LAPACK's error, not a silent inf."""
    rng = np.random.default_rng(8)
    A, Bm = rng.normal(size=(40, 3, 3)) + 3 * np.eye(3), rng.normal(size=(40, 3, 4))
    ref = -np.linalg.solve(A, Bm)
    assert np.abs(bt._neg_solve(A, Bm) - ref).max() <= TOL * np.abs(ref).max()
    A[7] = 0.0
    with pytest.raises(np.linalg.LinAlgError):
        bt._neg_solve(A, Bm)


def test_a_planar_base_solve_row_does_not_depend_on_its_batch():
    """A block that is not finite (or singular) goes to LAPACK alone: the other rows are the
    adjugate's of a batch without it, to the bit (a kept pass serves its rows to others)."""
    rng = np.random.default_rng(8)
    A, Bm = rng.normal(size=(40, 3, 3)) + 3 * np.eye(3), rng.normal(size=(40, 3, 4))
    ref = bt._neg_solve(A, Bm)
    A[5] = np.nan
    got = bt._neg_solve(A, Bm)
    keep = np.arange(40) != 5
    np.testing.assert_array_equal(got[keep], ref[keep])
    assert np.isnan(got[5]).all()
    np.testing.assert_array_equal(bt._neg_solve(A[keep][::3], Bm[keep][::3]), ref[keep][::3])


def test_every_mth_sample_of_a_kept_pass_is_served_from_it(samples, monkeypatch):
    """A pass at every m-th configuration of a kept one (a plan's knots among its dense
    samples) takes the kept rows, to the bit what pinocchio gives at those samples alone, and
    runs no crba; other samples are computed."""
    robot, Q, _, _, _ = samples
    dense = np.concatenate([Q, Q[:1] + 0.5])                       # K + 1 samples: m = 3 for 1 + K // 3
    QF = bt.qfull_batch(robot, None, dense)
    bt._mass_blocks(robot, QF)
    passes = []
    crba = bt._crba_blocks
    monkeypatch.setattr(bt, "_crba_blocks", lambda r, X: passes.append(len(X)) or crba(r, X))
    sub = QF[::3].copy()
    got = bt._mass_blocks(robot, sub)
    assert passes == []
    for a, b in zip(got, crba(robot, sub)):
        np.testing.assert_array_equal(a, b)
    bt._mass_blocks(robot, QF[1::3].copy())                         # not every m-th from the first
    assert passes == [len(QF[1::3])]


def test_inverse_dynamics_on_threads_sharing_the_robots_pool(samples):
    """The ModelPool is kept per robot and shared: calls from several threads at once (the
    service's callback threads) give each its own batch's torques, the single-thread ones to
    the bit (pinocchio's call holds the GIL, so the pool's one Data is never shared mid-call)."""
    robot, Q, QD, QDD, B = samples
    QF = bt.qfull_batch(robot, B, Q)
    rng = np.random.default_rng(9)
    jobs = [(rng.normal(size=(K, robot.model.nv)), rng.normal(size=(K, robot.model.nv))) for _ in range(4)]
    want = [bt.inverse_dynamics(robot, QF, V, A) for V, A in jobs]
    start, got = threading.Barrier(len(jobs)), [None] * len(jobs)

    def run(i):
        start.wait()
        got[i] = [bt.inverse_dynamics(robot, QF, *jobs[i]) for _ in range(50)]

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(jobs))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for w, g in zip(want, got):
        for x in g:
            np.testing.assert_array_equal(x, w)
