"""ffplan.planner.results.export and ``ffplan export``: CSV and ROS JointTrajectory JSON."""
from __future__ import annotations

import csv
import io
import json
import os
import stat

import numpy as np
import pytest

from plan_util import make_plan

from ffplan.planner.cli.main import main
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.results import export as ex

VALUE_TOL = 0.0   # CSV numbers are written with repr: they read back exactly


@pytest.fixture(scope="module")
def planar():
    return make_plan("planar3", "free-floating", T=2.0, N=10, base0=[0.1, -0.2, 0.3])


@pytest.fixture(scope="module")
def spatial():
    return make_plan("spatial7", "free-flying", T=1.5, N=6)


@pytest.fixture(scope="module")
def planar_file(planar, tmp_path_factory):
    return str(planar.save(tmp_path_factory.mktemp("plan") / "p.json"))


def _read_csv(path):
    lines = open(path).read().splitlines()
    comments = [ln for ln in lines if ln.startswith("#")]
    rows = list(csv.reader(io.StringIO("\n".join(ln for ln in lines if not ln.startswith("#")))))
    return comments, rows[0], np.array(rows[1:], dtype=float)


def test_csv_columns_units_and_values(planar, tmp_path):
    out = planar.to_csv(tmp_path / "p.csv", rate_hz=50)
    comments, header, data = _read_csv(out)
    names = planar.joint_names
    assert header == (["t"] + names + [f"{n}_vel" for n in names] + [f"{n}_acc" for n in names]
                      + [f"{n}_effort" for n in names] + ["base_x", "base_y", "base_theta", "ee_x", "ee_y"])
    units = [c for c in comments if c.startswith("# units: ")]
    assert len(units) == 1
    units = units[0][len("# units: "):].split(",")
    assert len(units) == len(header)
    assert units[:2] == ["s", "rad"] and units[1 + 3: 1 + 6] == ["rad/s"] * 3
    assert units[1 + 6: 1 + 9] == ["rad/s^2"] * 3 and units[1 + 9: 1 + 12] == ["N m"] * 3
    assert data.shape == (101, len(header))
    assert data[0, 0] == 0.0 and data[-1, 0] == 2.0
    np.testing.assert_allclose(np.diff(data[:, 0]), 0.02, rtol=1e-9)
    s = planar.sample(data[:, 0])
    np.testing.assert_allclose(data[:, 1:4], s.q, rtol=0, atol=VALUE_TOL)
    np.testing.assert_allclose(data[:, 10:13], s.tau, rtol=0, atol=VALUE_TOL)
    np.testing.assert_allclose(data[:, 13:16], s.base, rtol=0, atol=VALUE_TOL)
    np.testing.assert_allclose(data[-1, 16:18], planar.ee[-1], rtol=0, atol=1e-12)


def test_csv_spatial_columns(spatial, tmp_path):
    comments, header, data = _read_csv(spatial.to_csv(tmp_path / "s.csv", rate_hz=10))
    assert header[-10:] == ["base_x", "base_y", "base_z", "base_qx", "base_qy", "base_qz", "base_qw",
                            "ee_x", "ee_y", "ee_z"]
    assert len(header) == 1 + 4 * 7 + 10
    assert data.shape[0] == 16 and data[-1, 0] == 1.5
    assert "quaternion xyzw" in comments[0]


def test_joint_trajectory_is_shaped_like_ros(planar):
    d = planar.to_joint_trajectory(rate_hz=30)
    assert d["joint_names"] == planar.joint_names
    assert set(d["header"]) == {"stamp", "frame_id"}
    pts = d["points"]
    assert len(pts) == 61
    for p in pts:
        assert set(p) == {"positions", "velocities", "accelerations", "effort", "time_from_start"}
        assert all(len(p[k]) == 3 for k in ("positions", "velocities", "accelerations", "effort"))
        assert 0 <= p["time_from_start"]["nanosec"] < 10 ** 9 and isinstance(p["time_from_start"]["sec"], int)
    assert pts[-1]["time_from_start"] == {"sec": 2, "nanosec": 0}
    assert pts[1]["time_from_start"] == {"sec": 0, "nanosec": 33333333}
    s = planar.sample([0.0, 2.0])
    np.testing.assert_allclose(pts[-1]["positions"], s.q[-1], rtol=0, atol=0)
    np.testing.assert_allclose(pts[0]["effort"], s.tau[0], rtol=0, atol=0)
    extra = d["ffplan"]
    assert extra["schema"] == ex.TRAJECTORY_SCHEMA and len(extra["base"]) == len(extra["ee"]) == 61
    assert extra["base_fields"] == ["base_x", "base_y", "base_theta"]
    json.dumps(d, allow_nan=False)


@pytest.mark.parametrize("t,msg", [(0.0, (0, 0)), (1.5, (1, 500_000_000)), (1.9999999999, (2, 0)),
                                   (2.000000001, (2, 1))])
def test_duration_msg(t, msg):
    assert ex.duration_msg(t) == {"sec": msg[0], "nanosec": msg[1]}


@pytest.mark.parametrize("rate", [0, -1, float("nan"), float("inf"), "x", None, True])
def test_bad_rate_is_refused(planar, rate):
    with pytest.raises(InvalidRequestError) as e:
        planar.to_joint_trajectory(rate)
    assert e.value.field == "rate_hz"


def test_too_many_samples_are_refused(planar):
    with pytest.raises(InvalidRequestError) as e:
        ex.sample_uniform(planar, 1e7)
    assert "too many" in str(e.value)


def test_cli_export_csv_and_json(planar_file, tmp_path, capsys):
    assert main(["export", planar_file, "-o", str(tmp_path / "a.csv"), "--rate", "20"]) == 0
    _, header, data = _read_csv(tmp_path / "a.csv")
    assert header[0] == "t" and data.shape[0] == 41
    assert main(["export", planar_file, "-o", str(tmp_path / "a.json")]) == 0
    d = json.loads((tmp_path / "a.json").read_text())
    assert len(d["points"]) == 201                      # default 100 Hz
    assert main(["export", planar_file, "--format", "json", "-o", str(tmp_path / "a.txt")]) == 0
    assert json.loads((tmp_path / "a.txt").read_text())["joint_names"] == d["joint_names"]
    assert "written to" in capsys.readouterr().out


@pytest.mark.parametrize("rate", ["0", "-5", "abc", "nan"])
def test_cli_bad_rate_is_one_line_exit_2(planar_file, tmp_path, capsys, rate):
    assert main(["export", planar_file, "-o", str(tmp_path / "a.csv"), "--rate", rate]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--rate" in err and "INVALID_REQUEST" in err
    assert not (tmp_path / "a.csv").exists()


def test_cli_missing_output_directory_is_named(planar_file, tmp_path, capsys):
    missing = tmp_path / "nope" / "deeper"
    assert main(["export", planar_file, "-o", str(missing / "a.csv")]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "does not exist" in err
    assert not missing.exists()


def test_cli_unknown_suffix_needs_format(planar_file, tmp_path, capsys):
    assert main(["export", planar_file, "-o", str(tmp_path / "a.txt")]) == 2
    assert "--format" in capsys.readouterr().err


def test_cli_bad_plan_file(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert main(["export", str(bad), "-o", str(tmp_path / "a.csv")]) == 2
    assert "schema" in capsys.readouterr().err


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_written_files_follow_the_umask(planar, tmp_path, umask):
    old = os.umask(umask)
    try:
        a = ex.write_csv(planar, tmp_path / "a.csv", 10)
        b = ex.write_joint_trajectory(planar, tmp_path / "b.json", 10)
    finally:
        os.umask(old)
    for p in (a, b):
        assert stat.S_IMODE(os.stat(p).st_mode) == 0o666 & ~umask
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_write_output_replaces_atomically(tmp_path):
    p = tmp_path / "x.txt"
    ex.write_output(p, "one")
    ex.write_output(p, b"two")
    assert p.read_text() == "two"
    with pytest.raises(InvalidRequestError) as e:
        ex.write_output(tmp_path, "x", field="-o")
    assert e.value.field == "-o" and "directory" in str(e.value)
