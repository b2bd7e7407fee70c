"""The replay check (ffplan.planner.results.replay) and ``ffplan verify`` on plan files made by the test.

Honest plans: a joint trajectory and its base motion computed apart from the replay's
integrator (tests/indep_util.py: RK4 on pinocchio's centroidal momentum map, many steps per
interval, joints from a Bernstein-form Hermite), its end effector from the kinematics, or its
fuel by composite Gauss quadrature of the RNEA base wrench (the replay uses Simpson's rule).
Tampered copies change one claim each.
"""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
from indep_util import free_floating_base, jet_fuel

from ffplan.planner.results import replay as rp
from ffplan.planner.cli.main import main
from ffplan.planner.errors import PlanFileError
from ffplan.planner.results.plan import Plan
from ffplan.planner.model.robot import DATA_ROOT, attitude_distance, get_robot

SEED = 99
TOL_HONEST = 1e-6       # an honest plan replays to within this [m, rad] (measured 1e-8)
TOL_FUEL_HONEST = 1e-4  # and its fuel to this (relative; Gauss vs Simpson, measured 2e-6)
REF_RK4_STEPS = 60      # RK4 steps per knot interval of the honest base motion
TAMPER_RAD = 0.01       # attitude tamper [rad]
NOT_REPLAYED = {"max_ee_dev_m": None, "max_attitude_dev_rad": None, "passed": False}   # a plan's claim before replay


def _trajectory(robot, rng, N=16, T=2.0):
    """Rest-to-rest smooth joint motion between two random configurations."""
    t = np.linspace(0.0, T, N + 1)
    q0, q1 = robot.random_q(rng, margin=0.5), robot.random_q(rng, margin=0.5)
    q1 = q0 + 0.6 * (q1 - q0)
    s = t / T
    q = q0 + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, q1 - q0)
    qd = np.outer((30 * s**2 - 60 * s**3 + 30 * s**4) / T, q1 - q0)
    return t, q, qd


def _plan(robot, mode="free-floating", seed=SEED) -> Plan:
    rng = np.random.default_rng(seed)
    t, q, qd = _trajectory(robot, rng)
    base0 = robot.random_base(rng)
    metrics = {}
    if mode == "free-floating":
        base = free_floating_base(robot, t, q, qd, base0, steps=REF_RK4_STEPS)
    else:
        base = np.repeat(base0[None], len(t), axis=0)
        metrics["fuel"] = sum(jet_fuel(robot, t, q, qd, base0))
    ee = np.array([robot.ee_position(b, qq) for b, qq in zip(base, q)])
    return Plan(problem="test", status="solved",
                robot={"urdf": robot.relpath(), "root": robot.root, "ee_frame": robot.ee_frame},
                mode=mode, goal={"ee_position": ee[-1].tolist()}, joint_names=robot.joint_names,
                t=t, q=q, qd=qd, base=base, ee=ee, metrics=metrics, verification=dict(NOT_REPLAYED))


@pytest.fixture(scope="module")
def honest(robots, tmp_path_factory):
    """Honest plan files: planar3 and spatial7 free-floating, planar3 free-flying."""
    d = tmp_path_factory.mktemp("plans")
    out = {}
    for key, name, mode in (("planar3", "planar3", "free-floating"), ("spatial7", "spatial7", "free-floating"),
                            ("planar3-ff", "planar3", "free-flying")):
        p = _plan(robots[name], mode)
        out[key] = (p, p.save(d / f"{key}.json"))
    return out


def _verify(capsys, *argv):
    code = main(["verify", *map(str, argv)])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def _tampered(tmp_path, plan, name, fn):
    d = plan.to_dict()
    fn(d)
    p = tmp_path / name
    p.write_text(json.dumps(d))
    return p


def test_honest_plans_pass(honest, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)        # robot.urdf is relative to the repository root, not the cwd
    for key, (plan, path) in honest.items():
        rep = rp.replay(Plan.load(path))
        with capsys.disabled():
            print(f"\n{key}: ee {rep.max_ee_dev_m:.2e} m, attitude {rep.max_attitude_dev_rad:.2e} rad, base pos "
                  f"{rep.max_base_pos_dev_m:.2e} m, fuel rel {rep.fuel_rel_dev:.2e}")
        assert rep.passed and not rep.reasons
        assert rep.max_ee_dev_m < TOL_HONEST and rep.max_attitude_dev_rad < TOL_HONEST
        assert rep.max_base_pos_dev_m < TOL_HONEST and rep.final_ee_dev_m <= rep.max_ee_dev_m
        if plan.mode == "free-flying":
            assert rep.fuel_rel_dev < TOL_FUEL_HONEST
            assert rep.fuel_claimed == plan.metrics["fuel"]
        else:
            assert np.isnan(rep.fuel_replayed)
        code, out, _ = _verify(capsys, path)
        assert code == 0 and "PASS" in out and "exceeded" not in out


def test_honest_plan_moves_the_base(honest):
    """Not vacuous: the free-floating base really turns, so a replay that ignored it would be caught."""
    for key in ("planar3", "spatial7"):
        plan, _ = honest[key]
        r = get_robot(key)
        assert attitude_distance(r, plan.base[0], plan.base[-1]) > 10 * rp.ATT_TOL_RAD


def test_tampered_attitude_fails(honest, capsys, tmp_path):
    plan, _ = honest["planar3"]

    def add(delta):
        def fn(d):
            for row in d["base"][-3:]:
                row[2] += delta
        return fn

    bad = _tampered(tmp_path, plan, "bad.json", add(TAMPER_RAD))
    code, out, _ = _verify(capsys, bad)
    assert code == 1 and "FAIL" in out
    assert "base attitude deviation 0.01 rad at knot" in out, out
    # the tolerance is where it says: half of it passes, twice it fails
    assert _verify(capsys, _tampered(tmp_path, plan, "half.json", add(0.5 * rp.ATT_TOL_RAD)))[0] == 0
    assert _verify(capsys, _tampered(tmp_path, plan, "twice.json", add(2 * rp.ATT_TOL_RAD)))[0] == 1
    # a looser --att-tol accepts the 0.01 rad tamper
    assert _verify(capsys, bad, "--att-tol", "0.02")[0] == 0
    # JSON report names the deviation and the knot
    code, out, _ = _verify(capsys, bad, "--json")
    d = json.loads(out)
    assert code == 1 and d["passed"] is False and d["exit"] == 1
    assert d["max_attitude_dev_rad"] == pytest.approx(TAMPER_RAD, rel=1e-3)
    assert d["worst_attitude_knot"] >= len(plan.t) - 3
    assert any("attitude" in r for r in d["reasons"])


def test_tampered_spatial_attitude_and_ee_fail(honest, capsys, tmp_path):
    plan, _ = honest["spatial7"]
    rng = np.random.default_rng(SEED + 1)

    def rotate(d):
        ax = rng.normal(size=3)
        b = d["base"][-1]
        R = pin.exp3(ax / np.linalg.norm(ax) * TAMPER_RAD) @ pin.Quaternion(np.array(b[3:7])).toRotationMatrix()
        b[3:7] = pin.Quaternion(R).coeffs().tolist()

    code, out, _ = _verify(capsys, _tampered(tmp_path, plan, "rot.json", rotate), "--json")
    d = json.loads(out)
    assert code == 1 and d["max_attitude_dev_rad"] == pytest.approx(TAMPER_RAD, rel=1e-6)
    assert d["worst_attitude_knot"] == len(plan.t) - 1

    def move_ee(d):
        d["ee"][5][1] += 2 * rp.EE_TOL_M

    code, out, _ = _verify(capsys, _tampered(tmp_path, plan, "ee.json", move_ee))
    assert code == 1 and "end-effector deviation 0.002 m at knot 5" in out, out


def test_free_flying_fuel(honest, capsys, tmp_path):
    plan, _ = honest["planar3-ff"]
    wrong = _tampered(tmp_path, plan, "fuel.json", lambda d: d["metrics"].update(fuel=d["metrics"]["fuel"] * 1.05))
    code, out, _ = _verify(capsys, wrong)
    assert code == 1 and "fuel deviation" in out, out
    # 5 % is inside a 10 % tolerance
    assert _verify(capsys, wrong, "--fuel-tol", "0.1")[0] == 0
    none = _tampered(tmp_path, plan, "nofuel.json", lambda d: d["metrics"].update(fuel=None))
    code, out, _ = _verify(capsys, none)
    assert code == 1 and "claims no fuel" in out
    # a free-flying plan whose base moves contradicts "the jets hold the base"

    def drift(d):
        d["base"][-1][2] += TAMPER_RAD

    code, out, _ = _verify(capsys, _tampered(tmp_path, plan, "drift.json", drift))
    assert code == 1 and "attitude" in out


def test_zero_fuel_uses_absolute_floor(robots):
    """A motionless free-flying plan: claimed fuel 0, replayed 0; no division by zero."""
    r = robots["planar3"]
    t = np.linspace(0, 1, 5)
    q = np.tile(r.random_q(np.random.default_rng(1)), (5, 1))
    base = np.zeros((5, 3))
    ee = np.array([r.ee_position(base[0], qk) for qk in q])
    p = Plan("still", "solved", {"urdf": r.relpath(), "root": "planar", "ee_frame": "ee"}, "free-flying", {},
             r.joint_names, t, q, np.zeros_like(q), base, ee, metrics={"fuel": 0.0})
    rep = rp.replay(p)
    assert rep.passed and rep.fuel_replayed == 0.0 and rep.fuel_rel_dev == 0.0
    # a tiny claim is judged against the floor: |0 - claim| / FUEL_ABS_FLOOR
    p.metrics["fuel"] = 0.5 * rp.FUEL_REL_TOL * rp.FUEL_ABS_FLOOR
    assert rp.replay(p).passed
    p.metrics["fuel"] = 2 * rp.FUEL_REL_TOL * rp.FUEL_ABS_FLOOR
    rep = rp.replay(p)
    assert not rep.passed and rep.fuel_rel_dev == pytest.approx(2 * rp.FUEL_REL_TOL)


def test_invalid_files_exit_2(honest, capsys, tmp_path):
    plan, good = honest["planar3"]
    notplan = tmp_path / "other.json"
    notplan.write_text(json.dumps({"hello": "world"}))
    code, out, err = _verify(capsys, notplan)
    assert code == 2 and "not an ffplan plan" in err and "field: schema" in err
    assert len(err.strip().splitlines()) == 1
    junk = tmp_path / "junk.json"
    junk.write_text("{nope")
    code, _, err = _verify(capsys, junk)
    assert code == 2 and "not JSON" in err
    code, _, err = _verify(capsys, tmp_path / "missing.json")
    assert code == 2 and "cannot read plan file" in err

    def two_joints(d):                       # consistent with itself, not with the robot's 3 joints
        d["joint_names"] = d["joint_names"][:2]
        for k in ("q", "qd"):
            d[k] = [row[:2] for row in d[k]]

    code, _, err = _verify(capsys, _tampered(tmp_path, plan, "n.json", two_joints))
    assert code == 2 and "field: q" in err
    code, _, err = _verify(capsys, _tampered(tmp_path, plan, "mode.json", lambda d: d.update(mode="hover")))
    assert code == 2 and "field: mode" in err
    nan = _tampered(tmp_path, plan, "nan.json", lambda d: d["q"][3].__setitem__(1, None))
    code, _, err = _verify(capsys, nan)              # the schema: a solved plan has numbers only
    assert code == 2 and "field: q[3][1]" in err and "ffplan/plan@1" in err
    with pytest.raises(PlanFileError) as ei:          # the replay on its own says the same
        rp.replay(Plan.load(nan))
    assert ei.value.field == "q" and "non-finite" in str(ei.value)
    code, _, err = _verify(capsys, _tampered(tmp_path, plan, "t.json", lambda d: d["t"].reverse()))
    assert code == 2 and "field: t" in err
    code, _, err = _verify(capsys, _tampered(tmp_path, plan, "robot.json", lambda d: d["robot"].pop("ee_frame")))
    assert code == 2 and "field: robot.ee_frame" in err
    code, _, err = _verify(capsys, _tampered(tmp_path, plan, "metric.json",
                                             lambda d: d["metrics"].update(ipopt_iterations="many")))
    assert code == 2 and "field: metrics.ipopt_iterations" in err and len(err.strip().splitlines()) == 1
    # bad option values
    assert _verify(capsys, good, "--att-tol", "-1")[0] == 2


def test_failed_plan_without_trajectory(honest, capsys, tmp_path):
    plan, _ = honest["planar3"]

    def fail(d):
        d.update(status="failed", t=[], q=[], qd=[], base=[], ee=[], error={"code": "INFEASIBLE", "message": "x"})

    code, out, _ = _verify(capsys, _tampered(tmp_path, plan, "failed.json", fail))
    assert code == 1 and "no trajectory" in out


def test_several_files(honest, capsys, tmp_path):
    _, good = honest["planar3"]
    _, good2 = honest["spatial7"]
    bad = _tampered(tmp_path, honest["planar3"][0], "bad.json", lambda d: d["base"][-1].__setitem__(2, 5.0))
    junk = tmp_path / "junk.json"
    junk.write_text("[]")
    assert _verify(capsys, good, good2)[0] == 0
    code, out, _ = _verify(capsys, good, bad, good2)
    assert code == 1 and out.count("PASS") == 2 and out.count("FAIL") == 1
    code, out, err = _verify(capsys, good, bad, junk, "--json")
    lines = [json.loads(x) for x in out.strip().splitlines()]
    assert code == 2 and [x["exit"] for x in lines] == [0, 1, 2]
    assert lines[2]["error"]["code"] == "INVALID_REQUEST"


def test_verification_dict_goes_into_the_plan(honest, tmp_path):
    plan, _ = honest["planar3"]
    rep = rp.replay(plan)
    v = rp.verification_dict(rep)
    assert {"max_ee_dev_m", "max_attitude_dev_rad", "passed"} <= set(v)
    assert v["passed"] is True and v["max_ee_dev_m"] == rep.max_ee_dev_m
    plan.verification = v
    back = Plan.load(plan.save(tmp_path / "v.json"))        # nan fuel -> null, still valid JSON
    assert back.verification["passed"] is True and back.verification["fuel_replayed"] is None


def test_replay_api_errors(honest):
    plan, _ = honest["planar3"]
    d = plan.to_dict()
    d["robot"] = {"urdf": 5, "root": "planar", "ee_frame": "ee"}
    with pytest.raises(PlanFileError) as ei:
        rp.replay(Plan.from_dict(d))
    assert ei.value.field == "robot.urdf"


def test_console_subprocess(honest, tmp_path):
    """The real command: exit codes and no traceback."""
    _, good = honest["spatial7"]
    bad = _tampered(tmp_path, honest["spatial7"][0], "bad.json", lambda d: d["ee"][-1].__setitem__(0, 9.0))
    for path, want in ((good, 0), (bad, 1)):
        proc = subprocess.run([sys.executable, "-m", "ffplan", "verify", str(path)], cwd=DATA_ROOT,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == want, proc.stdout + proc.stderr
        assert "Traceback" not in proc.stderr


def test_planar_attitude_is_wrapped_per_knot(honest):
    """A planar plan whose claimed theta is its own plus whole turns (and, at two knots, a
    tamper across the +-pi seam) is measured knot by knot as attitude_distance measures it:
    the turns are no deviation, the tamper is."""
    plan, _ = honest["planar3"]
    turned = dataclasses.replace(plan, base=plan.base.copy())
    turned.base[:, 2] += 2 * np.pi * (np.arange(len(plan.t)) % 3)
    rep = rp.replay(turned)
    assert rep.passed and rep.max_attitude_dev_rad < TOL_HONEST
    turned.base[[3, 7], 2] += np.array([-2 * np.pi + TAMPER_RAD, 2 * np.pi - 2 * TAMPER_RAD])
    rep = rp.replay(turned)
    per_knot = [attitude_distance(get_robot("planar3"), a, b) for a, b in zip(rep.base_replayed, turned.base)]
    assert rep.max_attitude_dev_rad == max(per_knot) and rep.worst_attitude_knot == 7
    assert rep.max_attitude_dev_rad == pytest.approx(2 * TAMPER_RAD, rel=1e-6) and not rep.passed
