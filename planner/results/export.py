"""A plan sampled uniformly in time, as CSV or as a ROS ``trajectory_msgs/JointTrajectory`` dict.

Samples come from :func:`ffplan.planner.results.sampling.sample_plan` at
:func:`~ffplan.planner.results.sampling.uniform_times` (``rate_hz`` [Hz] from the
first knot, the last sample exactly at the plan's end time).

CSV (:func:`csv_text`, comma separated, ``#`` comment lines first):

* a line ``# ffplan export: ...`` (problem, mode, robot, rate),
* a line ``# units: s,rad,...``: the unit of every column, in column order,
* the header row, then one row per sample.  Columns: ``t``; one per joint named
  exactly as in ``joint_names`` (positions); ``<name>_vel``; ``<name>_acc``;
  ``<name>_effort`` (torques); the base pose ``base_x, base_y, base_theta`` (planar)
  or ``base_x, base_y, base_z, base_qx, base_qy, base_qz, base_qw``; the end effector
  ``ee_x, ee_y`` (planar) or ``ee_x, ee_y, ee_z``.  Numbers are written with
  Python's shortest round-trip ``repr``.

JSON (:func:`joint_trajectory`): ``{"header", "joint_names", "points": [{"positions",
"velocities", "accelerations", "effort", "time_from_start": {"sec", "nanosec"}}]}``
as ROS 2's JointTrajectory, plus an ``"ffplan"`` block outside the ROS fields with
the base pose and end effector per point and the units.

Files are written through a temporary file in the target folder and renamed, with
the permissions the process umask gives a new file.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.results.sampling import PlanSamples, plan_robot, sample_plan, uniform_times

if TYPE_CHECKING:   # Plan's methods call this module: importing plan.py here at run time would be a cycle
    from ffplan.planner.results.plan import Plan

DEFAULT_RATE_HZ = 100.0
MAX_SAMPLES = 2_000_000      # refuse exports larger than this many rows
FORMATS = ("csv", "json")
TRAJECTORY_SCHEMA = "ffplan/joint-trajectory@1"


def check_rate(rate_hz, field: str = "rate_hz") -> float:
    """``rate_hz`` as a float if it is a finite positive number [Hz]; else InvalidRequestError naming ``field``."""
    try:
        r = float(rate_hz)
    except (TypeError, ValueError):
        r = math.nan
    if isinstance(rate_hz, bool) or not (math.isfinite(r) and r > 0):
        raise InvalidRequestError("the sample rate must be a positive number", field=field, value=rate_hz,
                                  allowed="> 0 Hz")
    return r


def check_output(path, field: str = "output", suffixes: tuple[str, ...] = ()) -> Path:
    """An output path whose folder exists (and, if given, with one of ``suffixes``); else InvalidRequestError."""
    p = Path(path)
    if suffixes and p.suffix.lower() not in suffixes:
        raise InvalidRequestError(f"cannot tell the output format of {p.name}", field=field, value=str(p),
                                  allowed=" | ".join(f"*{s}" for s in suffixes))
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InvalidRequestError(f"output directory {parent} does not exist", field=field, value=str(p),
                                  hint=f"create {parent} first")
    if p.is_dir():
        raise InvalidRequestError(f"output {p} is a directory", field=field, value=str(p),
                                  allowed="a file path")
    return p


def write_output(path, data: str | bytes, field: str = "output") -> Path:
    """Write ``data`` to ``path`` atomically (temporary file beside it, then rename).

    The new file gets the umask's permissions (it is created with mode 0o666 & ~umask).
    Raises InvalidRequestError naming ``field`` when the folder is missing or not writable.
    """
    p = check_output(path, field=field)
    raw = data.encode() if isinstance(data, str) else data
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise InvalidRequestError(f"cannot write {p}: {exc.strerror}", field=field, value=str(p)) from exc
    return p


def sample_uniform(plan: "Plan", rate_hz: float = DEFAULT_RATE_HZ, field: str = "rate_hz") -> PlanSamples:
    """The plan sampled at ``rate_hz`` [Hz] from its first knot to its last (inclusive)."""
    r = check_rate(rate_hz, field)
    t = np.asarray(plan.t, dtype=float)
    if t.ndim == 1 and len(t) >= 2:
        count = (t[-1] - t[0]) * r
        if count > MAX_SAMPLES:
            raise InvalidRequestError(f"{count:.3g} samples is too many", field=field, value=rate_hz,
                                      allowed=f"at most {MAX_SAMPLES} samples over {t[-1] - t[0]:g} s")
        t = uniform_times(t[0], t[-1], r)
    return sample_plan(plan, t)


def _joint_units(plan: Plan) -> list[tuple[str, str, str, str]]:
    """Per joint: (position, velocity, acceleration, effort) units; metres / N for prismatic joints."""
    robot = plan_robot(plan)
    units = []
    for j in range(2, robot.model.njoints):
        prismatic = robot.model.joints[j].shortname().replace("JointModel", "").startswith("P")
        units.append(("m", "m/s", "m/s^2", "N") if prismatic else ("rad", "rad/s", "rad/s^2", "N m"))
    return units


def pose_columns(width: int) -> list[str]:
    """Names of the base-pose columns for a pose of ``width`` 3 (planar) or 7 (spatial)."""
    return ["base_x", "base_y", "base_theta"] if width == 3 else \
        ["base_x", "base_y", "base_z", "base_qx", "base_qy", "base_qz", "base_qw"]


def csv_columns(joint_names, pose_width: int, ee_width: int) -> list[str]:
    """The CSV header (see the module docstring)."""
    names = list(joint_names)
    return (["t"] + names + [f"{n}_vel" for n in names] + [f"{n}_acc" for n in names]
            + [f"{n}_effort" for n in names] + pose_columns(pose_width) + ["ee_x", "ee_y", "ee_z"][:ee_width])


def csv_text(plan: "Plan", rate_hz: float = DEFAULT_RATE_HZ, field: str = "rate_hz") -> str:
    """The plan sampled at ``rate_hz`` [Hz] as CSV text (see the module docstring)."""
    s = sample_uniform(plan, rate_hz, field)
    units = _joint_units(plan)
    pw, ew = s.base.shape[1], s.ee.shape[1]
    pose_units = ["m", "m", "rad"] if pw == 3 else ["m", "m", "m", "-", "-", "-", "-"]
    col_units = (["s"] + [u[0] for u in units] + [u[1] for u in units] + [u[2] for u in units]
                 + [u[3] for u in units] + pose_units + ["m"] * ew)
    rows = np.hstack([s.t[:, None], s.q, s.qd, s.qdd, s.tau, s.base, s.ee])
    lines = [f"# ffplan export: problem {plan.problem}, {plan.mode}, robot {plan.robot.get('urdf')}, "
             f"{check_rate(rate_hz, field):g} Hz from the plan's cubic Hermite interpolant"
             + ("" if pw == 3 else "; base quaternion xyzw"),
             "# units: " + ",".join(col_units),
             ",".join(csv_columns(plan.joint_names, pw, ew))]
    lines += [",".join(map(repr, r)) for r in rows.tolist()]
    return "\n".join(lines) + "\n"


def duration_msg(t: float) -> dict:
    """ROS ``builtin_interfaces/Duration`` of ``t`` >= 0 [s]: ``{"sec", "nanosec"}`` (nanosec < 1e9)."""
    ns = int(round(float(t) * 1e9))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def joint_trajectory(plan: "Plan", rate_hz: float = DEFAULT_RATE_HZ, field: str = "rate_hz") -> dict:
    """The plan sampled at ``rate_hz`` [Hz] as a ROS JointTrajectory dict (see the module docstring)."""
    s = sample_uniform(plan, rate_hz, field)
    t0 = float(s.t[0])
    points = [{"positions": s.q[k].tolist(), "velocities": s.qd[k].tolist(),
               "accelerations": s.qdd[k].tolist(), "effort": s.tau[k].tolist(),
               "time_from_start": duration_msg(s.t[k] - t0)} for k in range(len(s))]
    units = _joint_units(plan)
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
        "joint_names": list(plan.joint_names),
        "points": points,
        "ffplan": {
            "schema": TRAJECTORY_SCHEMA, "problem": plan.problem, "mode": plan.mode, "robot": plan.robot,
            "rate_hz": check_rate(rate_hz, field), "t0_s": t0,
            "base_fields": pose_columns(s.base.shape[1]), "base": s.base.tolist(),
            "ee_fields": ["ee_x", "ee_y", "ee_z"][: s.ee.shape[1]], "ee": s.ee.tolist(),
            "units": {"positions": [u[0] for u in units], "velocities": [u[1] for u in units],
                      "accelerations": [u[2] for u in units], "effort": [u[3] for u in units],
                      "base": "m, rad (planar theta); quaternion xyzw (spatial)", "ee": "m"},
        },
    }


def write_csv(plan: "Plan", path, rate_hz: float = DEFAULT_RATE_HZ, field: str = "output",
              rate_field: str = "rate_hz") -> Path:
    """Write :func:`csv_text` to ``path``; returns the path."""
    check_output(path, field=field)
    return write_output(path, csv_text(plan, rate_hz, rate_field), field=field)


def write_joint_trajectory(plan: "Plan", path, rate_hz: float = DEFAULT_RATE_HZ, field: str = "output",
                           rate_field: str = "rate_hz") -> Path:
    """Write :func:`joint_trajectory` as JSON to ``path``; returns the path."""
    check_output(path, field=field)
    text = json.dumps(joint_trajectory(plan, rate_hz, rate_field), allow_nan=False)
    return write_output(path, text + "\n", field=field)
