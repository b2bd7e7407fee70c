"""The reorientation seed: goals outside the start's PIW interval (planar free-floating robots).

For a goal in the PDW (paper Figs. 13-14) no workspace path inside one PIW interval reaches
it.  The seed instead

1. picks goal configurations ``q_g`` with ``R(q_g) = |goal - c0|`` and ``sigma_min(J*(q_g))``
   above twice the margin (:func:`goal_configurations`);
2. plans an OMPL ``RRTConnect`` path in *joint space* from ``q0`` to one of them whose states
   keep the singularity margin and the limits (:func:`joint_path`);
3. because the attitude change along a joint path is path dependent (Sec. VI-F), adds small
   joint-space loops at the start (Fig. 14's "small circles") in the joint plane where one
   loop turns the base most (:func:`best_loop`), and
4. tunes their radius so that the base ends at the attitude from which ``q_g`` puts the end
   effector on the goal (:func:`tune_loop_radius`, regula falsi on the replayed attitude).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot, wrap_angle
from ffplan.planner.planning.ompl_planner import rrt_connect
from ffplan.planner.planning.seed_trajectory import (
    Seed,
    SeedError,
    check_samples,
    rate_ratio,
    seed_margin,
    time_joint_path,
    timed_joint_path,
)
from ffplan.planner.problem.spec import Problem

__all__ = ["RHO_MAX", "ATT_TOL", "project_radius", "attitude_change", "densify", "loop", "goal_configurations",
           "joint_path", "best_loop", "tune_loop_radius", "reorientation_seed"]

RHO_MAX = 0.6              # largest reorientation loop radius [rad]
ATT_TOL = 1e-6             # attitude target tolerance [rad]
N_GOAL_TRIES = 120         # random projections onto R(q) = R_goal
N_PATH_TRIES = 8           # goal configurations tried by OMPL (best ranked first)
TUNE_SUBSTEPS = 6          # RK4 steps per interval of the quick replay while tuning


def project_radius(robot: Robot, q, R_goal: float, iters: int = 30):
    """Newton steps on R(q) = R_goal (minimum-norm), clipped to the limits. ``(q, |R - R_goal|)``."""
    q = np.array(q, dtype=float)
    for _ in range(iters):
        r = mo.ee_cm_distance(robot, q) - R_goal
        if abs(r) < 1e-10:
            break
        g = np.array([(mo.ee_cm_distance(robot, q + 1e-6 * e) - mo.ee_cm_distance(robot, q - 1e-6 * e))
                      / 2e-6 for e in np.eye(robot.n)])
        q = np.clip(q - r * g / max(float(g @ g), 1e-12), robot.lower, robot.upper)
    return q, abs(mo.ee_cm_distance(robot, q) - R_goal)


def attitude_change(robot: Robot, Qpath) -> float:
    """∫ z2(q) dq along a joint polyline (midpoint rule on each segment) [rad] (planar)."""
    tot = 0.0
    for a, b in zip(Qpath[:-1], Qpath[1:]):
        tot += float(mo.edm_matrix(robot, 0.5 * (a + b))[0] @ (b - a))
    return tot


def densify(Qpath, step: float) -> np.ndarray:
    """The polyline with points at most ``step`` apart [rad]. Shape (K', n)."""
    out = [Qpath[0]]
    for a, b in zip(Qpath[:-1], Qpath[1:]):
        k = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
        for s in np.linspace(0, 1, k + 1)[1:]:
            out.append((1 - s) * a + s * b)
    return np.array(out)


def loop(q0, u, w, rho: float, k: int, npts: int = 48) -> np.ndarray:
    """k joint-space circles of radius rho through q0 in the plane (u, w). Shape (k*npts+1, n)."""
    phi = np.linspace(0, 2 * np.pi * k, k * npts + 1)
    return q0 + rho * ((np.cos(phi) - 1)[:, None] * u + np.sin(phi)[:, None] * w)


class _Task:
    """The start, the goal and the validity test shared by the steps."""

    def __init__(self, problem: Problem, robot: Robot):
        self.problem, self.robot = problem, robot
        self.margin = seed_margin(problem)
        self.q0 = np.array(problem.start.q, dtype=float)
        self.th0 = float(problem.start.base[2])
        c0 = problem.start_com()[:2]
        self.goal = np.asarray(problem.goal.ee_position, dtype=float)
        self.Rg = float(np.linalg.norm(self.goal - c0))
        self.ang_goal = math.atan2(self.goal[1] - c0[1], self.goal[0] - c0[0])

    def valid_q(self, q) -> bool:
        """Within the joint limits and the singularity margin."""
        r = self.robot
        return bool(np.all(q >= r.lower) and np.all(q <= r.upper)
                    and mo.sigma_min(r, q) >= self.margin)

    def required_attitude(self, q) -> float:
        """The base attitude at which ``q`` puts the end effector on the goal's bearing [rad]."""
        rl = mo.ee_cm_vector(self.robot, q)
        return self.ang_goal - math.atan2(rl[1], rl[0])

    def mismatch_along(self, qc, Pd) -> float:
        """Attitude still missing at ``qc`` after the joint polyline ``Pd`` (predicted by z2) [rad]."""
        return float(wrap_angle(self.required_attitude(qc) - self.th0 - attitude_change(self.robot, Pd)))


def goal_configurations(task: _Task, rng: np.random.Generator) -> list[np.ndarray]:
    """Step 1: valid configurations on R(q) = R_goal with sigma_min >= 2 margin, ranked by the
    attitude mismatch a straight joint line would leave (and its length)."""
    robot = task.robot
    cands = []
    for _ in range(N_GOAL_TRIES):
        qc, err = project_radius(robot, rng.uniform(robot.lower, robot.upper), task.Rg)
        if err < 1e-8 and task.valid_q(qc) and mo.sigma_min(robot, qc) >= 2 * task.margin:
            cands.append(qc)
    if not cands:
        raise SeedError(f"no configuration with R(q) = {task.Rg:.3f} m keeps sigma_min(J*) >= "
                        f"{2 * task.margin:.3f}", field="goal.ee_position", value=task.goal.tolist(),
                        allowed="a goal radius reachable away from dynamic singularities")

    def rank(qc):
        Pd = densify(np.vstack([task.q0, qc]), 0.05)
        return abs(task.mismatch_along(qc, Pd)) + 0.05 * float(np.linalg.norm(qc - task.q0))
    return sorted(cands, key=rank)


@dataclass
class JointPath:
    """Step 2's result: goal configuration ``qg`` (n,), OMPL waypoints ``P`` (K, n), the densified
    path ``Pd`` (K', n) [rad] and the attitude ``mismatch`` it leaves [rad]."""

    qg: np.ndarray
    P: np.ndarray
    Pd: np.ndarray
    mismatch: float


def joint_path(task: _Task, cands, time_limit_s: float) -> JointPath:
    """Step 2: OMPL joint paths to the best-ranked candidates; the one with the least mismatch
    (plus 0.05 x its length) among the first three found."""
    robot = task.robot
    best = None
    tried = found = 0
    for qc in cands[:N_PATH_TRIES]:
        tried += 1
        P = rrt_connect(robot.n, robot.lower, robot.upper, task.valid_q, task.q0, qc,
                        min(time_limit_s, 0.5), range_frac=0.1, resolution=0.002)
        if P is None:
            continue
        found += 1
        Pd = densify(P, 0.01)
        d1 = task.mismatch_along(qc, Pd)
        score = abs(d1) + 0.05 * float(np.sum(np.linalg.norm(np.diff(Pd, axis=0), axis=1)))
        if best is None or score < best[0]:
            best = (score, JointPath(qc, P, Pd, d1))
        if abs(d1) < 0.02 or found >= 3:
            break
    if best is None:
        raise SeedError(f"OMPL found no joint path from the start to any of {tried} goal "
                        f"configurations keeping sigma_min(J*) >= {task.margin:.3f}",
                        field="goal.ee_position", value=task.goal.tolist(),
                        allowed="a goal whose configurations connect to the start")
    return best[1]


@dataclass
class Loop:
    """Step 3's result: the loop plane ``(u, w)`` (unit, shape (n,) each), its largest valid
    radius ``rho_max`` [rad], the attitude change of one loop of that radius ``dmax`` [rad]
    (same sign as the mismatch) and the number of loops ``k``."""

    u: np.ndarray
    w: np.ndarray
    rho_max: float
    dmax: float
    k: int


def best_loop(task: _Task, mismatch: float) -> Loop:
    """Step 3: over every joint plane and 8 directions of the circle's centre from q0, the
    largest valid radius up to :data:`RHO_MAX`; the loop that turns the base most."""
    robot, q0 = task.robot, task.q0
    E = np.eye(robot.n)
    options = []
    for i in range(robot.n):
        for j in range(i + 1, robot.n):
            for a in np.linspace(0, 2 * np.pi, 8, endpoint=False):
                uu = math.cos(a) * E[i] + math.sin(a) * E[j]
                ww = -math.sin(a) * E[i] + math.cos(a) * E[j]
                rr = RHO_MAX
                while rr > 0.05 and not all(task.valid_q(qq) for qq in loop(q0, uu, ww, rr, 1, 24)):
                    rr *= 0.8
                if rr > 0.05:
                    options.append((abs(attitude_change(robot, loop(q0, uu, ww, rr, 1))), uu, ww, rr))
    if not options:
        raise SeedError("no valid reorientation loop at the start", field="start.q",
                        value=q0.tolist(), allowed="a start away from limits and singularities")
    _, u, w, rho_max = max(options, key=lambda o: o[0])
    dmax = attitude_change(robot, loop(q0, u, w, rho_max, 1))
    if abs(mismatch) > ATT_TOL and abs(dmax) < 1e-9:
        raise SeedError("reorientation loops at the start do not change the attitude",
                        field="goal.ee_position", value=task.goal.tolist())
    if dmax * mismatch < 0:        # reverse the loop direction
        w, dmax = -w, -dmax
    k = max(1, int(math.ceil(abs(mismatch) / abs(dmax) - 1e-12))) if abs(mismatch) > ATT_TOL else 0
    return Loop(u, w, rho_max, dmax, k)


def tune_loop_radius(task: _Task, lp: Loop, jp: JointPath) -> tuple[float, np.ndarray]:
    """Step 4: the loop radius whose replayed knots end at the required attitude (Illinois
    regula falsi on ``(0, rho_max]``). Returns ``(rho [rad], the whole joint path (K, n))``."""
    problem, robot, q0 = task.problem, task.robot, task.q0

    def mismatch(rho):
        loops = loop(q0, lp.u, lp.w, rho, lp.k) if lp.k > 0 else q0[None, :]
        Qp = np.vstack([loops, jp.Pd[1:]])
        seed = time_joint_path(problem, robot, Qp, substeps=TUNE_SUBSTEPS)
        return float(wrap_angle(task.required_attitude(seed.q[-1]) - float(seed.base[-1, 2]))), Qp

    if lp.k == 0:
        return 0.0, mismatch(0.0)[1]
    a, b = 0.0, lp.rho_max
    fa, _ = mismatch(a)
    fb, Qp = mismatch(b)
    rho, side = b, 0
    for _ in range(25):
        if fa * fb > 0 or abs(fb) < ATT_TOL:
            break
        rho = (a * fb - b * fa) / (fb - fa)
        fr, Qp = mismatch(rho)
        if abs(fr) < ATT_TOL:
            break
        if fr * fb < 0:
            a, fa = b, fb
            side = 0
        else:
            fa *= 0.5 if side == 1 else 1.0
            side = 1
        b, fb = rho, fr
    return rho, Qp


def reorientation_seed(problem: Problem, robot: Robot, used_seed: int, time_limit_s: float,
                       band_msg: str) -> Seed:
    """The reorientation seed (module docstring); checked like every seed (no PIW band).

    Raises:
        SeedError: the start is within the singularity margin, or a step finds nothing.
    """
    task = _Task(problem, robot)
    if not task.valid_q(task.q0):
        raise SeedError("the start is within the singularity margin", field="start.q",
                        value=task.q0.tolist(), allowed=f"sigma_min(J*) >= {task.margin}")
    cands = goal_configurations(task, np.random.default_rng(problem.solver.seed))
    jp = joint_path(task, cands, time_limit_s)
    lp = best_loop(task, jp.mismatch)
    rho, Qp = tune_loop_radius(task, lp, jp)
    seed, rep = timed_joint_path(problem, robot, Qp)
    seed.rng_seed, seed.path = used_seed, Qp
    seed.planner_name = "RRTConnect (joint space) + reorientation"
    check = check_samples(problem, robot, rep, None, task.margin)
    check.checks.update(max_rate_ratio=rate_ratio(problem, seed.qd), loops=lp.k,
                        loop_radius_rad=float(rho))
    seed.record(check)
    seed.message = (f"{band_msg}: reorientation seed — {lp.k} joint-space loop(s) of radius "
                    f"{rho:.3f} rad at the start, then a joint RRTConnect path to a configuration "
                    f"with R = {task.Rg:.3f} m; min sigma {seed.min_sigma:.4f}; final ee error "
                    f"{seed.ee_error(task.goal):.2e} m"
                    + ("" if check.ok else f"; check failed at {check.reason}"))
    return seed
