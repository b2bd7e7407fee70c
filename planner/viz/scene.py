"""What the animation and the browser view draw: the robot's shapes from its model, the plan's scene.

* :func:`base_box` (from :mod:`ffplan.planner.model.body`) — the spacecraft as a box: from the URDF's collision (else visual)
  geometry of the root link when it has a box, cylinder or sphere; otherwise the
  box of uniform density with the base's mass and principal moments of inertia.
* :func:`link_segments` — the arm as straight segments fixed in the joint frames:
  from each joint's origin to each child joint's origin and to the end-effector
  frame (pinocchio's joint placements; no geometry needed).
* :func:`world_segments` — those segments in W for one configuration.
* :func:`frame_samples` — the plan sampled at the frame rate (real time, the last frame at the end).
* :func:`plan_obstacles` — the obstacles of the plan's problem (the plan JSON does
  not store them): from ``plan.extra["obstacles"]``, a problem given by the caller,
  or the shipped problem the plan names.
"""
from __future__ import annotations

import logging

import numpy as np
import pinocchio as pin

from ffplan.planner.errors import FFPlanError, InvalidRequestError
from ffplan.planner.model.body import BaseBox, base_box  # noqa: F401  (scene.BaseBox, scene.base_box for the views)
from ffplan.planner.model.robot import PROBLEMS_DIR, Robot
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.sampling import PlanSamples, sample_plan, uniform_times

log = logging.getLogger(__name__)

DEFAULT_FPS = 25          # frames (animation) / key frames (browser view) per second of plan time
MAX_FPS = 120
MAX_FRAMES = 3000


def link_segments(robot: Robot) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """The arm's segments, each fixed in a joint frame: ``(joint id, start, end)`` [m], start/end shape (3,).

    One segment from each manipulator joint's origin to each child joint's origin, and one to
    the end-effector frame from the joint that carries it.
    """
    m = robot.model
    segs = []
    for j in range(2, m.njoints):
        for c in range(j + 1, m.njoints):
            if m.parents[c] == j:
                segs.append((j, np.zeros(3), np.array(m.jointPlacements[c].translation)))
    ee = m.frames[robot.ee_id]
    if ee.parentJoint >= 2:
        segs.append((int(ee.parentJoint), np.zeros(3), np.array(ee.placement.translation)))
    return segs


def joint_placements(robot: Robot, base, q) -> list:
    """World placements (``pin.SE3``) of every joint, index = pinocchio joint id (1 = the base)."""
    pin.forwardKinematics(robot.model, robot.data, robot.qfull(base, q))
    return [pin.SE3(robot.data.oMi[j]) for j in range(robot.model.njoints)]


def world_segments(robot: Robot, base, q, segments=None) -> np.ndarray:
    """:func:`link_segments` in W for one configuration [m]. Shape (S, 2, 3)."""
    oMi = joint_placements(robot, base, q)
    segs = link_segments(robot) if segments is None else segments
    return np.array([[oMi[j].act(a), oMi[j].act(b)] for j, a, b in segs]).reshape(len(segs), 2, 3)


def joint_origins(robot: Robot, base, q) -> np.ndarray:
    """Origins of the manipulator joints in W [m]. Shape (n, 3)."""
    oMi = joint_placements(robot, base, q)
    return np.array([oMi[j].translation for j in range(2, robot.model.njoints)])


def base_corners(robot: Robot, box: BaseBox, base) -> np.ndarray:
    """The base box's corners in W [m]. Shape (8, 3)."""
    oMb = joint_placements(robot, base, np.zeros(robot.n))[1]
    return box.corners() @ oMb.rotation.T + oMb.translation


def _vec3(x) -> np.ndarray:
    out = np.zeros(3)
    out[: len(x)] = x
    return out


def obstacle_extent(o: dict) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners [m] of an axis-aligned box around an obstacle dict. Shape (3,) each."""
    c = _vec3(o["center"])
    if o["type"] == "sphere":
        ext = np.full(3, float(o["radius"]))
    elif o["type"] == "capsule":
        ext = np.abs(_vec3(o["half_axis"])) + float(o["radius"])
    else:
        ext = np.resize(np.asarray(o["half_extents"], dtype=float), 3)
    return c - ext, c + ext


def capsule_outline(o: dict, axes: tuple[int, int] = (0, 1), n: int = 24) -> np.ndarray:
    """The outline [m] of a capsule dict projected on W's ``axes``: the stadium around the
    projected axis (the projection of a ball is a disc of the same radius). Shape (2 n, 2)."""
    c, ha = _vec3(o["center"]), _vec3(o["half_axis"])
    i, j = axes
    a2, b2, r = np.array([c[i] - ha[i], c[j] - ha[j]]), np.array([c[i] + ha[i], c[j] + ha[j]]), float(o["radius"])
    d = b2 - a2
    th = float(np.arctan2(d[1], d[0])) if np.linalg.norm(d) > 0 else 0.0
    s = np.linspace(-np.pi / 2, np.pi / 2, n)
    arc_b = b2 + r * np.column_stack([np.cos(th + s), np.sin(th + s)])
    arc_a = a2 + r * np.column_stack([np.cos(th + np.pi + s), np.sin(th + np.pi + s)])
    return np.vstack([arc_b, arc_a])


def capsule_mesh(o: dict, n: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A surface grid [m] of a capsule dict (for ``plot_surface``): a sphere of its radius split at
    the equator across its axis, each half moved to one end. Shapes (n + 2, n) each."""
    c, ha, r = _vec3(o["center"]), _vec3(o["half_axis"]), float(o["radius"])
    L = float(np.linalg.norm(ha))
    z = ha / L if L > 0 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    u = np.linspace(0, 2 * np.pi, n)
    v = np.concatenate([np.linspace(0, np.pi / 2, n // 2 + 1), np.linspace(np.pi / 2, np.pi, n // 2 + 1)])
    U, V = np.meshgrid(u, v)
    side = np.where(np.arange(len(v)) <= n // 2, 1.0, -1.0)[:, None]
    P = (c[:, None, None] + side[None] * ha[:, None, None]
         + r * (np.cos(U) * np.sin(V))[None] * x[:, None, None] + r * (np.sin(U) * np.sin(V))[None] * y[:, None, None]
         + r * np.cos(V)[None] * z[:, None, None])
    return P[0], P[1], P[2]


def obstacle_dicts(obstacles) -> list[dict]:
    """Obstacles as ``{"type", "center", "radius" | "half_extents" | "half_axis"}`` dicts (from dicts
    or problem obstacles)."""
    out = []
    for o in obstacles or ():
        d = o.to_dict() if hasattr(o, "to_dict") else dict(o)
        if d.get("type") not in ("sphere", "box", "capsule"):
            log.warning("obstacle of type %r is not drawn", d.get("type"))
            continue
        out.append(d)
    return out


def plan_obstacles(plan, problem=None) -> list[dict]:
    """The obstacles to draw with a plan (see the module docstring).

    Args:
        plan: the plan.
        problem: a problem name, TOML path or ``Problem`` to take them from; default: the
            plan's ``extra["obstacles"]`` if present, else the shipped problem the plan names
            (none when the plan's problem is not a shipped one).

    Raises:
        FFPlanError (ProblemError, UnknownProblemError, ...): ``problem`` was given and cannot be loaded.
    """
    if problem is not None:
        return obstacle_dicts(load_problem(problem).obstacles)
    extra = plan.extra.get("obstacles") if isinstance(plan.extra, dict) else None
    if extra is not None:
        return obstacle_dicts(extra)
    if not (PROBLEMS_DIR / f"{plan.problem}.toml").is_file():
        return []
    try:
        pr = load_problem(plan.problem)
    except FFPlanError as exc:
        log.info("no obstacles drawn: shipped problem %s does not load (%s)", plan.problem, exc)
        return []
    log.info("obstacles from the shipped problem %s (%d)", plan.problem, len(pr.obstacles))
    return obstacle_dicts(pr.obstacles)


def scene_bounds(points: np.ndarray, margin: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners of the points' bounding box, widened by ``margin`` of its largest side
    (cubic for equal-aspect axes). Shapes (d,), (d,)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    side = float(np.max(hi - lo)) * (1 + 2 * margin) or 1.0
    mid = (lo + hi) / 2
    return mid - side / 2, mid + side / 2


def check_fps(fps, field: str = "fps") -> int:
    """``fps`` as an int in [1, MAX_FPS] (a whole number, or a string of one); else InvalidRequestError
    naming ``field``."""
    try:
        f = float(fps)
    except (TypeError, ValueError):
        f = float("nan")
    if isinstance(fps, bool) or not (np.isfinite(f) and f == int(f) and 1 <= f <= MAX_FPS):
        raise InvalidRequestError(f"frames per second must be a whole number from 1 to {MAX_FPS}", field=field,
                                  value=fps, allowed=f"1 .. {MAX_FPS}")
    return int(f)


def frame_samples(plan, fps: int, field: str = "fps") -> PlanSamples:
    """The plan sampled every ``1 / fps`` [s] from its first knot, the last frame at its end time.

    Raises PlanFileError (no trajectory) or InvalidRequestError (more than MAX_FRAMES frames, naming ``field``).
    """
    fps = check_fps(fps, field)
    t = np.asarray(plan.t, dtype=float)
    if t.ndim != 1 or len(t) < 2:
        return sample_plan(plan, [0.0])   # raises the PlanFileError that says why there is nothing to draw
    frames = (t[-1] - t[0]) * fps + 1
    if frames > MAX_FRAMES:
        raise InvalidRequestError(f"{frames:.0f} frames is too many", field=field, value=fps,
                                  allowed=f"at most {MAX_FRAMES} frames over {t[-1] - t[0]:g} s")
    return sample_plan(plan, uniform_times(t[0], t[-1], fps))
