"""Robot loading: the shipped robots, and typed errors for bad input (also through the CLI)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.cli.main import main
from ffplan.planner.errors import (
    FrameNotFoundError,
    InertiaError,
    RobotError,
    UnknownRobotError,
    UnknownRootJointError,
    URDFNotFoundError,
)
from ffplan.planner.model.robot import (
    DATA_ROOT,
    ROBOTS_DIR,
    attitude_distance,
    get_robot,
    load_robot,
    normalize_base,
    normalize_quaternion,
    robot_catalog,
    wrap_angle,
)

DATA = Path(__file__).parent / "data"
# expected structure of the shipped robots: name -> (n joints, nb base dofs)
EXPECTED = {"planar2": (2, 3), "planar3": (3, 3), "spatial6": (6, 6), "spatial7": (7, 6)}
TOL_EXACT = 1e-12          # floating identities (quaternion round trips, R orthogonality)


def test_catalog_lists_the_four_robots():
    assert sorted(robot_catalog()) == sorted(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_shipped_robot_loads(name):
    r = get_robot(name)
    n, nb = EXPECTED[name]
    assert (r.n, r.nb) == (n, nb)
    assert r.model.nv == n + nb
    assert r.planar == (nb == 3)
    assert np.all(r.model.gravity.vector == 0.0), "robots are in orbit: gravity must be zero"
    assert r.model.existFrame(r.ee_frame) and r.ee_id < len(r.model.frames)
    assert len(r.joint_names) == n and len(set(r.joint_names)) == n
    assert r.lower.shape == r.upper.shape == (n,) and np.all(r.lower < r.upper)
    assert np.all(r.velocity_limit > 0) and np.all(r.effort_limit > 0)
    masses = [r.model.inertias[j].mass for j in range(1, r.model.njoints)]
    assert min(masses) > 0
    assert r.total_mass == pytest.approx(sum(masses), rel=TOL_EXACT)
    assert r.base_mass > r.arm_mass > 0, "the spacecraft should be heavier than its arm"
    # configuration helpers round-trip
    rng = np.random.default_rng(1)
    base, q = r.random_base(rng), r.random_q(rng)
    b2, q2 = r.split(r.qfull(base, q))
    assert np.allclose(q2, q, atol=TOL_EXACT)
    assert attitude_distance(r, b2, base) < TOL_EXACT
    assert np.allclose(b2[: 2 if r.planar else 3], base[: 2 if r.planar else 3], atol=TOL_EXACT)
    R = r.base_rotation(base)
    assert np.allclose(R.T @ R, np.eye(3), atol=TOL_EXACT)
    # gravity zero => rnea at rest is zero (no generalised gravity force)
    assert np.allclose(pin.rnea(r.model, r.data, r.qfull(base, q), np.zeros(r.model.nv),
                                np.zeros(r.model.nv)), 0.0, atol=TOL_EXACT)


def test_attitude_distance_small_and_large_angles(robots):
    rng = np.random.default_rng(3)
    for name in ("planar3", "spatial7"):
        r = robots[name]
        for ang in (1e-10, 1e-6, 0.3, 2.9):
            b = r.random_base(rng)
            if r.planar:
                b2 = b.copy()
                b2[2] += ang + 2 * np.pi            # wrapped
            else:
                ax = rng.normal(size=3)
                R = pin.exp3(ax / np.linalg.norm(ax) * ang) @ r.base_rotation(b)
                b2 = np.concatenate([b[:3], -pin.Quaternion(R).coeffs()])   # q and -q: same attitude
            assert attitude_distance(r, b, b2) == pytest.approx(ang, rel=1e-6, abs=TOL_EXACT)


def test_unknown_robot_name():
    with pytest.raises(UnknownRobotError) as ei:
        get_robot("planar9")
    assert ei.value.field == "robot" and "planar2" in ei.value.allowed


def test_missing_urdf(tmp_path):
    missing = tmp_path / "nope.urdf"
    with pytest.raises(URDFNotFoundError) as ei:
        load_robot(missing, "planar", "ee")
    e = ei.value
    assert e.field == "robot.urdf" and str(missing) in str(e)
    assert e.to_dict()["code"] == "INVALID_PROBLEM"


def test_unknown_root_type():
    with pytest.raises(UnknownRootJointError) as ei:
        load_robot(DATA / "two_body.urdf", "floating", "ee")
    e = ei.value
    assert e.field == "robot.root" and e.value == "floating"
    assert "planar" in e.allowed and "free-flyer" in e.allowed


def test_missing_ee_frame():
    with pytest.raises(FrameNotFoundError) as ei:
        load_robot(ROBOTS_DIR / "planar3.urdf", "planar", "gripper")
    e = ei.value
    assert e.field == "robot.ee_frame" and e.value == "gripper" and "gripper" in str(e)
    assert "ee" in e.allowed.split(", "), "the message lists frames that do exist"


@pytest.mark.parametrize("fname, field, words", [
    ("bad_inertia.urdf", "joint1.inertia", "not positive definite"),
    ("triangle_inertia.urdf", "joint1.inertia", "triangle inequality"),
    ("zero_mass.urdf", "joint1.mass", "non-positive mass"),
])
def test_bad_inertia(fname, field, words):
    with pytest.raises(InertiaError) as ei:
        load_robot(DATA / fname, "planar", "ee")
    assert ei.value.field == field and words in str(ei.value) and fname in str(ei.value)


def test_malformed_urdf():
    with pytest.raises(RobotError) as ei:
        load_robot(DATA / "malformed.urdf", "planar", "ee")
    assert ei.value.field == "robot.urdf" and "XML" in str(ei.value)


def test_valid_two_body_loads_both_roots():
    for root, nb in (("planar", 3), ("free-flyer", 6)):
        r = load_robot(DATA / "two_body.urdf", root, "ee")
        assert (r.n, r.nb) == (1, nb)
        assert np.all(r.model.gravity.vector == 0.0)


# --- the CLI on bad robot input: one error line, exit 2, no traceback ---------------------------------

def _plan_for(urdf, root="planar", ee_frame="ee") -> dict:
    """A structurally valid 2-knot free-floating plan JSON for a 1-joint planar robot."""
    return {"schema": "ffplan/plan@1", "problem": "bad-robot", "status": "solved",
            "robot": {"urdf": str(urdf), "root": root, "ee_frame": ee_frame}, "mode": "free-floating",
            "goal": {"ee_position": [1.0, 0.0]}, "joint_names": ["joint1"], "t": [0.0, 1.0],
            "q": [[0.0], [0.1]], "qd": [[0.0], [0.0]], "base": [[0, 0, 0], [0, 0, 0]],
            "ee": [[1.0, 0.0], [1.0, 0.0]],
            "metrics": {k: None for k in ("ee_error_m", "base_attitude_change_rad", "fuel", "effort",
                                          "min_sigma_jstar", "solve_time_s", "ipopt_iterations",
                                          "ipopt_status")},
            "verification": {"max_ee_dev_m": None, "max_attitude_dev_rad": None, "passed": False}}


BAD_CASES = [  # (label, urdf, root, ee_frame, words the error line must contain)
    ("missing", "tests/data/does_not_exist.urdf", "planar", "ee", "URDF file not found"),
    ("root", "tests/data/two_body.urdf", "wheeled", "ee", "unknown root joint 'wheeled'"),
    ("frame", "tests/data/two_body.urdf", "planar", "tool0", "end-effector frame 'tool0'"),
    ("inertia", "tests/data/bad_inertia.urdf", "planar", "ee", "not positive definite"),
]


def _write_bad_plans(tmp_path):
    paths = []
    for label, urdf, root, ee, _ in BAD_CASES:
        p = tmp_path / f"{label}.json"
        p.write_text(json.dumps(_plan_for(urdf, root, ee)))
        paths.append(str(p))
    return paths


def test_cli_bad_robot_in_process(tmp_path, capsys):
    for path, (label, *_, words) in zip(_write_bad_plans(tmp_path), BAD_CASES):
        code = main(["verify", path])
        out, err = capsys.readouterr()
        lines = err.strip().splitlines()
        assert code == 2, label
        assert len(lines) == 1 and words in lines[0] and "INVALID_PROBLEM" in lines[0], (label, err)
        assert "Traceback" not in err + out


def test_cli_bad_robot_subprocess(tmp_path):
    """The real process: one stderr line per bad file, exit 2, no traceback."""
    paths = _write_bad_plans(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "ffplan", "verify", *paths], cwd=DATA_ROOT,
                          capture_output=True, text=True, timeout=120)
    lines = proc.stderr.strip().splitlines()
    print(proc.stderr)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr + proc.stdout
    assert len(lines) == len(BAD_CASES)
    for line, path, (label, *_, words) in zip(lines, paths, BAD_CASES):
        assert path in line and words in line, (label, line)


def test_pose_helpers(robots):
    """Quaternion / base normalisation, angle wrapping, the end effector in the base frame."""
    assert np.allclose(normalize_quaternion([0, 0, 0, 2.0]), [0, 0, 0, 1])
    assert np.allclose(wrap_angle([np.pi, -np.pi, 3 * np.pi / 2, 0.1]), [-np.pi, -np.pi, -np.pi / 2, 0.1])
    r7, r3 = robots["spatial7"], robots["planar3"]
    b = normalize_base(r7, [1.0, 2, 3, 0, 0, 3.0, 4.0])
    assert np.allclose(b, [1, 2, 3, 0, 0, 0.6, 0.8])
    p = np.array([1.0, 2.0, 7.0])
    assert np.array_equal(normalize_base(r3, p), p) and normalize_base(r3, p) is not p
    q = r3.random_q(np.random.default_rng(0))
    assert np.array_equal(r3.ee_local(q), r3.ee_position(r3.identity_base(), q))
