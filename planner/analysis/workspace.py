"""Fixed-spacecraft, constrained-attitude and free workspaces (paper Sec. IV-B, Figs. 4-5).

* **Fixed spacecraft workspace**: the jets hold the base at its start pose;
  end-effector positions of the real chain for joints within the limits.
* **Constrained (spacecraft attitude) workspace**: the attitude is held
  (reaction wheels), the position is free, so the CM stays at ``c0``; the
  end effector is the VM end point with the VG at ``c0`` and the first VM
  link at that attitude (:class:`~ffplan.planner.analysis.vm.VirtualManipulator`).
* **Free workspace**: nothing controlled; the intersection over all base
  attitudes of the constrained workspaces.

Planar robots: occupancy grids in W (cells of ``resolution`` [m] in a square
centred on the CM).  A cell is occupied when a joint sample lands in it; a
3 x 3 morphological closing then fills sampling holes (it fills gaps of up
to one cell and can only extend concave boundary notches by one cell).  The
free workspace is the AND over ``n_attitudes`` attitudes of the constrained
grid rotated about the CM (nearest-cell lookup).

Spatial robots: radial shells about the CM: ``[R_min, R_max]`` of each
workspace, and for the free workspace the radii at which the constrained
workspace covers every direction (direction bins of a Fibonacci sphere).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import Robot
from ffplan.planner.analysis.vm import VirtualManipulator, rodrigues

log = logging.getLogger(__name__)


@dataclass
class OccupancyGrid:
    """Cells ``occupied[i, j]`` with centres ``origin + (i + 0.5, j + 0.5) * resolution`` in W.

    ``origin`` (2,) [m] is the lower-left corner, ``resolution`` [m] the cell size.
    """

    origin: np.ndarray
    resolution: float
    occupied: np.ndarray

    @property
    def area(self) -> float:
        """Occupied area [m^2]."""
        return float(self.occupied.sum()) * self.resolution ** 2

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the grid [m] (for imshow)."""
        nx, ny = self.occupied.shape
        x0, y0 = self.origin
        return (x0, x0 + nx * self.resolution, y0, y0 + ny * self.resolution)

    def centres(self) -> np.ndarray:
        """Cell centres [m]. Shape (nx, ny, 2)."""
        nx, ny = self.occupied.shape
        x = self.origin[0] + (np.arange(nx) + 0.5) * self.resolution
        y = self.origin[1] + (np.arange(ny) + 0.5) * self.resolution
        return np.stack(np.meshgrid(x, y, indexing="ij"), -1)

    def index(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices ``(i, j, inside)`` of points (K, 2)."""
        P = np.atleast_2d(np.asarray(points, dtype=float))
        ij = np.floor((P[:, :2] - self.origin) / self.resolution).astype(np.int64)
        nx, ny = self.occupied.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
        return np.clip(ij[:, 0], 0, nx - 1), np.clip(ij[:, 1], 0, ny - 1), inside

    def contains(self, points) -> np.ndarray:
        """Occupancy at points (K, 2) [m]. Shape (K,) bool."""
        i, j, inside = self.index(points)
        return inside & self.occupied[i, j]

    def radii(self, centre) -> tuple[float, float]:
        """``(min, max)`` distance of occupied cell centres from ``centre`` [m] (nan if empty)."""
        if not self.occupied.any():
            return (float("nan"), float("nan"))
        d = np.linalg.norm(self.centres()[self.occupied] - np.asarray(centre)[:2], axis=1)
        return float(d.min()), float(d.max())


def _close(mask: np.ndarray) -> np.ndarray:
    """3 x 3 morphological closing (dilate, then erode) of a boolean grid."""
    def shifted(m, fill):
        p = np.pad(m, 1, constant_values=fill)
        return [p[1 + dx: 1 + dx + m.shape[0], 1 + dy: 1 + dy + m.shape[1]]
                for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    dil = np.logical_or.reduce(shifted(mask, False))
    return np.logical_and.reduce(shifted(dil, False)) | mask


@dataclass
class PlanarWorkspaces:
    """The three workspaces of a planar robot (Sec. IV-B) as occupancy grids in W.

    Attributes:
        robot_name: robot.
        com: the system CM in W (fixed under free floating) [m]. Shape (3,).
        base0: start base pose ``[x, y, theta]``; the fixed workspace holds it,
            the constrained one holds its attitude ``theta``.
        resolution: cell size [m]; n_samples: joint samples; n_attitudes: attitudes intersected.
        fixed, constrained, free: :class:`OccupancyGrid` on one common grid.
    """

    robot_name: str
    com: np.ndarray
    base0: np.ndarray
    resolution: float
    n_samples: int
    n_attitudes: int
    fixed: OccupancyGrid
    constrained: OccupancyGrid
    free: OccupancyGrid

    def to_dict(self) -> dict:
        """Areas [m^2] and radial extents about the CM [m]."""
        d = {"robot": self.robot_name, "kind": "planar", "resolution_m": self.resolution,
             "n_samples": self.n_samples, "n_attitudes": self.n_attitudes,
             "com_m": [float(x) for x in self.com], "base0": [float(x) for x in self.base0]}
        for name in ("fixed", "constrained", "free"):
            g = getattr(self, name)
            d[name] = {"area_m2": g.area, "radius_about_cm_m": list(g.radii(self.com))}
        return d


def _joint_samples(robot: Robot, n_samples: int, rng) -> np.ndarray:
    if robot.n <= 2:
        k = max(2, int(round(n_samples ** (1 / robot.n))))
        axes = [np.linspace(robot.lower[i], robot.upper[i], k) for i in range(robot.n)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, robot.n)
    return rng.uniform(robot.lower, robot.upper, size=(n_samples, robot.n))


def planar_workspaces(robot: Robot, q0=None, base0=None, resolution: float = 0.025,
                      n_samples: int = 400_000, n_attitudes: int = 72, seed: int = 0,
                      chunk: int = 200_000) -> PlanarWorkspaces:
    """Fixed, constrained-attitude and free workspaces of a planar robot (Figs. 4-5).

    Args:
        q0, base0: start state fixing the CM (defaults: q = 0 clipped to the
            limits, base at the origin of W).
        resolution: cell size [m]; n_samples: joint samples (a full grid for
            n <= 2, seeded uniform samples otherwise); n_attitudes: base
            attitudes over [0, 2 pi) intersected for the free workspace.
    """
    if not robot.planar:
        raise InvalidRequestError("planar_workspaces needs a planar robot", field="robot",
                                  value=robot.name, allowed="planar robots (spatial: spatial_workspaces)")
    if not (resolution > 0 and math.isfinite(resolution)):
        raise InvalidRequestError("resolution must be > 0", field="resolution", value=resolution,
                                  allowed="> 0 [m]")
    b0 = robot.identity_base() if base0 is None else np.asarray(base0, dtype=float)
    qq0 = np.clip(np.zeros(robot.n), robot.lower, robot.upper) if q0 is None else np.asarray(q0)
    vm = VirtualManipulator.from_robot(robot, base0=b0, q0=qq0)
    c = vm.vg
    rng = np.random.default_rng(seed)
    Q = _joint_samples(robot, n_samples, rng)
    # square grid about the CM large enough for the fixed workspace
    reach = float(np.linalg.norm(robot.ee_position(b0, qq0) - c[:2]))
    span = reach + float(np.sum(np.linalg.norm(vm.joint_trans, axis=1))
                         + np.linalg.norm(vm.ee_trans) + np.linalg.norm(b0[:2] - c[:2]))
    half = resolution * math.ceil(span / resolution + 2)
    n = int(round(2 * half / resolution))
    origin = c[:2] - half
    fixed = np.zeros((n, n), dtype=bool)
    cons = np.zeros((n, n), dtype=bool)
    grid = OccupancyGrid(origin=origin, resolution=resolution, occupied=fixed)
    for k in range(0, len(Q), chunk):
        part = Q[k: k + chunk]
        for mask, pts in ((fixed, vm.fixed_base_end_point(b0, part)),
                          (cons, vm.end_point(b0[2], part))):
            i, j, inside = grid.index(pts)
            mask[i[inside], j[inside]] = True
    fixed, cons = _close(fixed), _close(cons)
    cgrid = OccupancyGrid(origin=origin, resolution=resolution, occupied=cons)
    centres = cgrid.centres().reshape(-1, 2)
    free = cons.reshape(-1).copy()
    for th in np.linspace(0, 2 * np.pi, n_attitudes, endpoint=False)[1:]:
        # p is reachable at attitude theta0 + th iff Rot(-th) (p - c) + c is reachable at theta0
        R = rodrigues(np.array([0, 0, 1.0]), -th)[0, :2, :2]
        free &= cgrid.contains((centres - c[:2]) @ R.T + c[:2])
    return PlanarWorkspaces(robot_name=robot.name, com=c.copy(), base0=b0, resolution=resolution,
                            n_samples=len(Q), n_attitudes=n_attitudes,
                            fixed=OccupancyGrid(origin, resolution, fixed),
                            constrained=cgrid,
                            free=OccupancyGrid(origin, resolution, free.reshape(n, n)))


@dataclass
class SpatialWorkspaces:
    """Radial shells about the CM of a spatial robot's workspaces.

    Attributes:
        fixed_shell: ``(min, max)`` distance from the CM ``com`` of the end
            effector with the spacecraft held at ``base0`` [m].
        constrained_shell: ``(min, max)`` of ``R(q) = |p_E - c|`` (attitude held,
            CM fixed; independent of which attitude) [m].
        free_shells: radius intervals where the constrained workspace (at the
            start attitude) covers every direction bin, so every attitude reaches
            the whole sphere [m]; a sampled estimate.
        radius_bins: bin edges [m], shape (B+1,); coverage: fraction of the
            ``n_directions`` direction bins hit per radius bin, shape (B,).
    """

    robot_name: str
    com: np.ndarray
    base0: np.ndarray
    n_samples: int
    n_directions: int
    fixed_shell: tuple
    constrained_shell: tuple
    free_shells: list
    radius_bins: np.ndarray
    coverage: np.ndarray

    def to_dict(self) -> dict:
        return {"robot": self.robot_name, "kind": "spatial", "n_samples": self.n_samples,
                "n_directions": self.n_directions, "com_m": [float(x) for x in self.com],
                "fixed_shell_m": [float(x) for x in self.fixed_shell],
                "constrained_shell_m": [float(x) for x in self.constrained_shell],
                "free_shells_m": [[float(a), float(b)] for a, b in self.free_shells],
                "max_direction_coverage": float(self.coverage.max()) if len(self.coverage) else 0.0}


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` nearly uniform unit vectors. Shape (n, 3)."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    r = np.sqrt(1 - z * z)
    phi = np.pi * (1 + 5 ** 0.5) * k
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)


def spatial_workspaces(robot: Robot, q0=None, base0=None, n_samples: int = 200_000,
                       n_directions: int = 100, dr: float = 0.05, seed: int = 0) -> SpatialWorkspaces:
    """Radial shells of the fixed, constrained and free workspaces of a spatial robot.

    ``n_directions`` direction bins (nearest of a Fibonacci sphere, about
    ``sqrt(4 pi / n)`` rad wide) and radius bins of ``dr`` [m].
    """
    if robot.planar:
        raise InvalidRequestError("spatial_workspaces needs a spatial robot", field="robot",
                                  value=robot.name, allowed="free-flyer robots")
    b0 = robot.identity_base() if base0 is None else np.asarray(base0, dtype=float)
    qq0 = np.clip(np.zeros(robot.n), robot.lower, robot.upper) if q0 is None else np.asarray(q0)
    vm = VirtualManipulator.from_robot(robot, base0=b0, q0=qq0)
    c = vm.vg
    rng = np.random.default_rng(seed)
    Q = rng.uniform(robot.lower, robot.upper, size=(n_samples, robot.n))
    pf = vm.fixed_base_end_point(b0, Q)
    df = np.linalg.norm(pf - c, axis=1)
    pc = vm.end_point(b0[3:7], Q) - c
    R = np.linalg.norm(pc, axis=1)
    dirs = fibonacci_sphere(n_directions)
    u = pc / np.maximum(R, 1e-12)[:, None]
    nearest = np.argmax(u @ dirs.T, axis=1)
    edges = np.arange(0.0, R.max() + dr, dr)
    rb = np.clip(np.digitize(R, edges) - 1, 0, len(edges) - 2)
    hit = np.zeros((len(edges) - 1, n_directions), dtype=bool)
    hit[rb, nearest] = True
    cov = hit.mean(axis=1)
    full = cov >= 1.0
    shells = []
    for k in np.flatnonzero(full):
        a, b = float(edges[k]), float(edges[k + 1])
        if shells and abs(shells[-1][1] - a) < 1e-12:
            shells[-1] = (shells[-1][0], b)
        else:
            shells.append((a, b))
    return SpatialWorkspaces(robot_name=robot.name, com=c.copy(), base0=b0, n_samples=n_samples,
                             n_directions=n_directions, fixed_shell=(float(df.min()), float(df.max())),
                             constrained_shell=(float(R.min()), float(R.max())), free_shells=shells,
                             radius_bins=edges, coverage=cov)


def workspaces(robot: Robot, **kw):
    """:func:`planar_workspaces` or :func:`spatial_workspaces` by the robot's root joint."""
    return planar_workspaces(robot, **kw) if robot.planar else spatial_workspaces(robot, **kw)
