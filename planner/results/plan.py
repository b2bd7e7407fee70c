"""The plan result and its JSON (schema ``ffplan/plan@1``, described in docs/plan-format.md).

A :class:`Plan` is what every planner (OCP, EDM baseline, straight line)
returns and what ``ffplan verify`` / the service / batch read and write.
:meth:`Plan.save` and :meth:`Plan.load` are the file pair (atomic write; typed
errors naming the field on read); the JSON Schema of the format is checked by
``Plan.load(path, validate=True)`` (:mod:`ffplan.planner.results.schema`).
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ffplan.planner.errors import PlanFileError
from ffplan.planner.results import export
from ffplan.planner.results.sampling import PlanSamples, sample_plan
from ffplan.planner.results.schema import check_plan_json

SCHEMA = "ffplan/plan@1"
STATUSES = ("solved", "failed")
REQUIRED = ("schema", "problem", "status", "robot", "mode", "goal", "joint_names", "t", "q", "qd",
            "base", "ee", "metrics", "verification")
METRIC_KEYS = ("ee_error_m", "base_attitude_change_rad", "fuel", "effort", "min_sigma_jstar",
               "solve_time_s", "ipopt_iterations", "ipopt_status")


def json_safe(x: Any) -> Any:
    """A JSON-safe copy of ``x``: numpy arrays to lists, numpy scalars to Python numbers,
    non-finite floats to None, paths to strings (what the plan JSON and the CLI write)."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (np.floating, float)):
        f = float(x)
        return f if math.isfinite(f) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    return x


@dataclass
class Plan:
    """A planned (or failed) motion.

    Attributes:
        problem: problem name.
        status: ``"solved"`` or ``"failed"``.
        robot: ``{"urdf": path relative to the repo root, "root", "ee_frame"}``.
        mode: ``"free-floating"`` or ``"free-flying"``.
        goal: goal as given in the problem (in W).
        joint_names: Shape (n,).
        t: knot times [s]. Shape (N+1,).
        q, qd: joint angles [rad] and rates [rad/s]. Shape (N+1, n).
        base: base pose in W. Shape (N+1, 3) planar ``[x, y, theta]`` or (N+1, 7).
        ee: end-effector position in W [m]. Shape (N+1, 2|3).
        metrics: see :data:`METRIC_KEYS` (plus any extra figures).
        verification: ``{"max_ee_dev_m", "max_attitude_dev_rad", "passed", ...}``.
        error: ``{"code", "message", "field"?}`` when failed; an INFEASIBLE fixed-duration plan
            may add ``"suggested_duration_s"`` [s] (see :func:`ffplan.planner.planning.session.plan`).
        extra: anything else worth keeping (seed, timings, planner name).
    """

    problem: str
    status: str
    robot: dict
    mode: str
    goal: dict
    joint_names: list
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    base: np.ndarray
    ee: np.ndarray
    metrics: dict = field(default_factory=dict)
    verification: dict = field(default_factory=dict)
    error: dict | None = None
    extra: dict = field(default_factory=dict)

    @property
    def solved(self) -> bool:
        return self.status == "solved"

    def sample(self, t) -> PlanSamples:
        """The plan at times ``t`` [s] (shape (K,)): q, qd, qdd, torques, base pose, end effector, CM.

        Returns a :class:`ffplan.planner.results.sampling.PlanSamples` (shapes in its docstring);
        see :func:`ffplan.planner.results.sampling.sample_plan`.
        """
        return sample_plan(self, t)

    def to_csv(self, path: str | Path, rate_hz: float = 100.0) -> Path:
        """Write the plan sampled at ``rate_hz`` [Hz] as CSV (:mod:`ffplan.planner.results.export`)."""
        return export.write_csv(self, path, rate_hz)

    def to_joint_trajectory(self, rate_hz: float = 100.0) -> dict:
        """The plan sampled at ``rate_hz`` [Hz] as a ROS ``trajectory_msgs/JointTrajectory`` dict
        (:func:`ffplan.planner.results.export.joint_trajectory`)."""
        return export.joint_trajectory(self, rate_hz)

    def to_dict(self) -> dict[str, Any]:
        d = {
            "schema": SCHEMA, "problem": self.problem, "status": self.status, "robot": self.robot,
            "mode": self.mode, "goal": self.goal, "joint_names": list(self.joint_names),
            "t": self.t, "q": self.q, "qd": self.qd, "base": self.base, "ee": self.ee,
            "metrics": {**{k: None for k in METRIC_KEYS}, **self.metrics},
            "verification": self.verification,
        }
        if self.error is not None:
            d["error"] = self.error
        if self.extra:
            d["extra"] = self.extra
        return json_safe(d)

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, d: dict) -> "Plan":
        if not isinstance(d, dict):
            raise PlanFileError("plan must be a JSON object", value=type(d).__name__)
        if d.get("schema") != SCHEMA:
            raise PlanFileError("not an ffplan plan", field="schema", value=d.get("schema"), allowed=SCHEMA)
        missing = [k for k in REQUIRED if k not in d]
        if missing:
            raise PlanFileError(f"plan is missing {', '.join(missing)}", field=missing[0], allowed=", ".join(REQUIRED))
        if d["status"] not in STATUSES:
            raise PlanFileError("bad plan status", field="status", value=d["status"], allowed=" | ".join(STATUSES))
        for k in ("robot", "goal", "metrics", "verification"):
            if not isinstance(d[k], dict):
                raise PlanFileError(f"plan field {k} must be a JSON object", field=k,
                                    value=type(d[k]).__name__, allowed="object")
        if not (isinstance(d["joint_names"], list) and all(isinstance(x, str) for x in d["joint_names"])):
            raise PlanFileError("plan field joint_names must be a list of strings", field="joint_names",
                                value=d["joint_names"], allowed="list of strings")
        arr = {}
        for k in ("t", "q", "qd", "base", "ee"):
            try:
                arr[k] = np.asarray(d[k], dtype=float)
            except (TypeError, ValueError) as exc:
                raise PlanFileError(f"plan field {k} is not a numeric array", field=k) from exc
        n = len(d["joint_names"])
        if arr["t"].ndim != 1:
            raise PlanFileError(f"plan field t has shape {arr['t'].shape}", field="t", allowed="(N+1,)")
        N1 = len(arr["t"])
        if d["status"] == "solved":
            for k in ("q", "qd"):
                if arr[k].shape != (N1, n):
                    raise PlanFileError(f"plan field {k} has shape {arr[k].shape}", field=k,
                                        allowed=f"({N1}, {n}) = (len(t), len(joint_names))")
            for k, widths in (("base", (3, 7)), ("ee", (2, 3))):
                if arr[k].ndim != 2 or arr[k].shape[0] != N1 or arr[k].shape[1] not in widths:
                    raise PlanFileError(f"plan field {k} has shape {arr[k].shape}", field=k,
                                        allowed=f"({N1}, {' or '.join(map(str, widths))})")
        return cls(problem=d["problem"], status=d["status"], robot=d["robot"], mode=d["mode"],
                   goal=d["goal"], joint_names=list(d["joint_names"]), metrics=dict(d["metrics"]),
                   verification=dict(d["verification"]), error=d.get("error"), extra=d.get("extra", {}),
                   **arr)

    def save(self, path: str | Path) -> Path:
        """Write the plan JSON to ``path`` atomically (temporary file in the same folder, fsync,
        rename; missing folders are created) and return the path.  Read it back with :meth:`load`."""
        return write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path, *, validate: bool = False) -> "Plan":
        """Read a plan file written by :meth:`save` (or by ``ffplan plan -o`` / the service).

        Args:
            path: the plan JSON file.
            validate: also check the file against the JSON Schema (docs/schema/plan.schema.json),
                after the checks of :meth:`from_dict`, as ``ffplan verify`` does.

        Raises:
            PlanFileError: unreadable file, not JSON, not a valid ``ffplan/plan@1`` plan (the
                error names the field).
        """
        d = read_plan_json(path)
        plan = cls.from_dict(d)
        if validate:
            check_plan_json(d)
        return plan


def read_plan_json(path: str | Path) -> Any:
    """The decoded JSON of a plan file; :class:`PlanFileError` (field ``path``) when it cannot be read."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise PlanFileError(f"cannot read plan file {p}: {exc.strerror}", field="path", value=str(p)) from exc
    except UnicodeDecodeError as exc:
        raise PlanFileError(f"plan file {p} is not UTF-8 text: {exc.reason}", field="path", value=str(p)) from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFileError(f"plan file {p} is not JSON: {exc}", field="path", value=str(p)) from exc


def current_umask() -> int:
    """The process's file-mode creation mask, read without changing it where the OS allows
    (``/proc/self/status`` on Linux; elsewhere set and restored at once)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, fsync, rename):
    a reader never sees a partial file, and a killed writer leaves only a ``.*.tmp`` file.
    The file gets the mode a plain ``open(path, "w")`` would give (``0o666`` less the umask),
    not the private ``0o600`` of the temporary file."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "w", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return p


def write_json_atomic(path: str | Path, obj: Any, indent: int | None = None) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (:func:`write_text_atomic`)."""
    return write_text_atomic(path, json.dumps(json_safe(obj), indent=indent, allow_nan=False))
