"""The PIW cache: analyses kept in the process (a memo) and on disk (one JSON file per key).

A PIW analysis takes seconds to minutes; its result depends only on the robot model
and the analysis arguments, so :class:`PIWCache` keeps it:

* in a memo of the process (``(key, robot name) -> PIWResult``), and
* on disk as ``<folder>/<key>.json`` (schema :data:`CACHE_SCHEMA`), ``folder`` by default
  :func:`ffplan.planner.cache.cache_dir` ``("piw")``: ``$FFPLAN_CACHE_DIR/piw``.

The key hashes the URDF file's content, root joint, end-effector frame, the model's
numbers, every analysis argument, :data:`CACHE_VERSION`, the sources of the analysis
(:data:`CODE_FILES`) and the pinocchio / numpy versions.  A cache file that is
unreadable, malformed, for another key, or whose spot check fails (stored singular
points singular, radii = R(q), intervals consistent) is recomputed and rewritten
(atomically); a folder that cannot be written is skipped.  Logged at debug level.

:func:`default_cache` is the process' instance (the planning session may hold its own).
"""
from __future__ import annotations

import hashlib
import json
import logging
import math
import threading
from pathlib import Path
from typing import Callable

import numpy as np
import pinocchio as pin

from ffplan.planner.analysis.intervals import subtract_intervals
from ffplan.planner.analysis.jacobians import KINDS, ROWS
from ffplan.planner.analysis.piw_result import PIWResult
from ffplan.planner.analysis.reach import model_fingerprint
from ffplan.planner.analysis.singular_set import SINGULAR_TOL, SingularSet
from ffplan.planner.analysis.vm import VirtualManipulator
from ffplan.planner.cache import cache_dir
from ffplan.planner.model import momentum as mo
from ffplan.planner.model import robot as robot_mod
from ffplan.planner.model.robot import Robot
from ffplan.planner.results.plan import write_json_atomic

log = logging.getLogger(__name__)

__all__ = ["CACHE_VERSION", "CACHE_SCHEMA", "CACHE_MAX_FILES", "CODE_FILES", "PIWCache",
           "default_cache", "cache_key"]

CACHE_VERSION = 2        # bump when a change of the analysis changes its results (disk cache key)
CACHE_SCHEMA = "ffplan/piw-cache@1"
CACHE_MAX_FILES = 200     # on writing, the oldest files beyond this many are removed

_ANALYSIS = Path(__file__).resolve().parent
CODE_FILES = tuple(_ANALYSIS / f"{name}.py" for name in (
    "jacobians", "zero_set", "intervals", "singular_set", "singular_grid", "singular_sampled",
    "singular_traced", "singularity", "reach", "piw", "vm")) + (
    Path(mo.__file__), Path(robot_mod.__file__))
_CODE_HASH: list = []     # sha256 of CODE_FILES, computed once per process


def _code_hash() -> str:
    """Hash of the sources that determine the analysis' numbers (an edit invalidates the cache)."""
    if not _CODE_HASH:
        h = hashlib.sha256()
        for path in CODE_FILES:
            try:
                h.update(path.read_bytes())
            except OSError:
                h.update(f"<{path.name} unreadable>".encode())
        _CODE_HASH.append(h.hexdigest())
    return _CODE_HASH[0]


def cache_key(robot: Robot, args: dict) -> tuple[str, dict]:
    """``(hex key, key material)``: URDF content, root joint, end-effector frame, model numbers,
    every analysis argument, :data:`CACHE_VERSION`, the analysis sources and library versions.

    Kept on the robot object per URDF modification time and arguments (every plan asks for
    its PIW band: hashing the URDF and the model each time cost milliseconds)."""
    try:
        mtime = robot.urdf_path.stat().st_mtime_ns
    except OSError:
        mtime = None
    memo = robot.__dict__.setdefault("_piw_cache_keys", {})
    mkey = (mtime, json.dumps(args, sort_keys=True))
    hit = memo.get(mkey) if mtime is not None else None
    if hit is None:
        hit = _cache_key(robot, args)
        if mtime is not None:
            memo[mkey] = hit
    return hit


def _cache_key(robot: Robot, args: dict) -> tuple[str, dict]:
    try:
        urdf = hashlib.sha256(robot.urdf_path.read_bytes()).hexdigest()
    except OSError:
        urdf = "unreadable:" + str(robot.urdf_path)
    material = {"version": CACHE_VERSION, "urdf_sha256": urdf, "root": robot.root,
                "ee_frame": robot.ee_frame, "model": model_fingerprint(robot), "args": args,
                "code": _code_hash(), "pinocchio": pin.__version__, "numpy": np.__version__}
    text = json.dumps(material, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest(), material


def _set_to_json(S: SingularSet | None):
    if S is None:
        return None
    return {"robot_name": S.robot_name, "rows": S.rows, "kind": S.kind, "method": S.method,
            "q": S.q.tolist(), "radius": S.radius.tolist(), "component": S.component.tolist(),
            "segments": S.segments.tolist(), "sigma_max": float(S.sigma_max),
            "resolution": S.resolution}


def _set_from_json(d, robot: Robot) -> SingularSet | None:
    """Rebuild a :class:`SingularSet`; ``ValueError`` / ``KeyError`` / ``TypeError`` if malformed."""
    if d is None:
        return None
    q = np.array(d["q"], dtype=float).reshape(-1, robot.n) if len(d["q"]) else np.zeros((0, robot.n))
    if q.ndim != 2 or q.shape[1] != robot.n:
        raise ValueError("singular points of the wrong shape")
    radius = np.array(d["radius"], dtype=float).reshape(-1)
    comp = np.array(d["component"], dtype=int).reshape(-1)
    segs = np.array(d["segments"], dtype=int).reshape(-1, 2)
    if len(radius) != len(q) or len(comp) != len(q):
        raise ValueError("singular set arrays of different lengths")
    if len(segs) and (segs.min() < 0 or segs.max() >= len(q)):
        raise ValueError("segment index out of range")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(radius))):
        raise ValueError("non-finite singular point")
    if d["kind"] not in KINDS or d["rows"] not in ROWS or not isinstance(d["resolution"], dict):
        raise ValueError("bad singular set header")
    return SingularSet(robot_name=robot.name, rows=str(d["rows"]), kind=str(d["kind"]),
                       method=str(d["method"]), q=q, radius=radius, component=comp, segments=segs,
                       sigma_max=float(d["sigma_max"]), resolution=dict(d["resolution"]))


def _intervals_from_json(v) -> list[tuple[float, float]]:
    out = [(float(a), float(b)) for a, b in v]
    for (a, b), nxt in zip(out, out[1:] + [None]):
        if not (math.isfinite(a) and math.isfinite(b) and a <= b) or (nxt and nxt[0] < b):
            raise ValueError("intervals not finite, ordered and disjoint")
    return out


def _piw_to_json(res: PIWResult, key: str, material: dict) -> dict:
    return {"schema": CACHE_SCHEMA, "key": key, "key_material": material,
            "result": {"rows": res.rows, "margin": res.margin, "joint_range": res.joint_range,
                       "reachable": list(res.reachable),
                       "pdw_intervals": [list(x) for x in res.pdw_intervals],
                       "piw_intervals": [list(x) for x in res.piw_intervals],
                       "com0": [float(x) for x in res.com0], "planar": bool(res.planar),
                       "sigma_min_piw": (float(res.sigma_min_piw) if math.isfinite(res.sigma_min_piw)
                                         else None),
                       "singular": _set_to_json(res.singular),
                       "fixed_singular": _set_to_json(res.fixed_singular)}}


def _piw_from_json(d, robot: Robot, key: str, material: dict) -> PIWResult:
    """The cached result, or ``ValueError`` / ``KeyError`` / ``TypeError`` when the file is
    not for this key, malformed, or fails a spot check against pinocchio."""
    if not isinstance(d, dict) or d.get("schema") != CACHE_SCHEMA:
        raise ValueError("not a PIW cache file")
    if d.get("key") != key or d.get("key_material") != material:
        raise ValueError("stale: the key does not match")
    r = d["result"]
    if (r["rows"], r["joint_range"], float(r["margin"])) != (material["args"]["rows"],
                                                             material["args"]["joint_range"],
                                                             material["args"]["margin"]):
        raise ValueError("result does not match its key")
    reach = tuple(float(x) for x in r["reachable"])
    if len(reach) != 2 or not (0 <= reach[0] <= reach[1] < math.inf):
        raise ValueError("bad reachable radii")
    pdw = _intervals_from_json(r["pdw_intervals"])
    piw = _intervals_from_json(r["piw_intervals"])
    if any(a < reach[0] - 1e-12 or b > reach[1] + 1e-12 for a, b in piw):
        raise ValueError("PIW outside the reachable radii")
    com0 = np.array(r["com0"], dtype=float)
    if com0.shape != (3,) or not np.all(np.isfinite(com0)) or bool(r["planar"]) != robot.planar:
        raise ValueError("bad CM / planar flag")
    sing = _set_from_json(r["singular"], robot)
    fixed = _set_from_json(r["fixed_singular"], robot)
    if sing is None:
        raise ValueError("no singular set")
    # the intervals are what the stored singular set and reachable radii give
    if sing.radius_intervals() != pdw or subtract_intervals(reach, pdw, float(r["margin"])) != piw:
        raise ValueError("intervals inconsistent with the stored singular set")
    # spot check: a few stored singular points are singular and have the stored radius
    if len(sing.q):
        vm = VirtualManipulator.from_robot(robot)
        for k in np.unique(np.linspace(0, len(sing.q) - 1, 3).astype(int)):
            if abs(float(vm.radius(sing.q[k])) - sing.radius[k]) > 1e-9:
                raise ValueError("stored radius differs from R(q)")
            if mo.sigma_min(robot, sing.q[k], rows=sing.rows) >= SINGULAR_TOL:
                raise ValueError("stored singular point is not singular")
        if np.any((sing.radius < pdw[0][0] - 1e-9) | (sing.radius > pdw[-1][1] + 1e-9)):
            raise ValueError("singular radius outside the PDW")
    smin = r["sigma_min_piw"]
    return PIWResult(robot_name=robot.name, rows=str(r["rows"]), margin=float(r["margin"]),
                     reachable=reach, pdw_intervals=pdw, piw_intervals=piw, com0=com0,
                     planar=robot.planar, joint_range=str(r["joint_range"]), singular=sing,
                     fixed_singular=fixed, sigma_min_piw=float("nan") if smin is None else float(smin))


def _load_cached(path: Path, robot: Robot, key: str, material: dict) -> PIWResult | None:
    try:
        text = path.read_text()
    except FileNotFoundError:
        log.debug("PIW cache miss: %s", path)
        return None
    except OSError as exc:
        log.debug("PIW cache unreadable (%s): %s", exc, path)
        return None
    try:
        return _piw_from_json(json.loads(text), robot, key, material)
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as exc:
        log.debug("PIW cache file %s rejected (%s: %s); recomputing", path, type(exc).__name__, exc)
        return None


def _prune(folder: Path, keep: int) -> None:
    """Remove the least recently modified cache files beyond ``keep`` (stale keys pile up as
    the code or the robots change)."""
    try:
        files = sorted(folder.glob("*.json"), key=lambda f: f.stat().st_mtime, reverse=True)
        for f in files[keep:]:
            f.unlink()
            log.debug("PIW cache pruned: %s", f)
    except OSError as exc:
        log.debug("PIW cache not pruned (%s)", exc)


class PIWCache:
    """PIW analyses kept in the process and on disk (module docstring).

    Args:
        folder: the on-disk folder; default (None) :func:`ffplan.planner.cache.cache_dir` ``("piw")``,
            evaluated at each use (so ``FFPLAN_CACHE_DIR`` may change).
        disk: read and write the on-disk files (the memo is always used).
        max_files: on writing, the least recently modified files beyond this many are removed.

    ``stats`` counts the lookups answered from the memory memo, from disk, and computed.
    """

    def __init__(self, folder: str | Path | None = None, *, disk: bool = True,
                 max_files: int = CACHE_MAX_FILES):
        self._folder = None if folder is None else Path(folder)
        self.disk = disk
        self.max_files = int(max_files)
        self.memo: dict = {}
        self.stats = {"memory": 0, "disk": 0, "computed": 0}
        self._lock = threading.Lock()

    @property
    def folder(self) -> Path:
        """The on-disk folder in use now."""
        return self._folder if self._folder is not None else cache_dir("piw")

    def clear(self) -> None:
        """Forget the memo (the files stay)."""
        with self._lock:
            self.memo.clear()

    def get(self, robot: Robot, args: dict, compute: Callable[[], PIWResult], *,
            disk: bool = True) -> PIWResult:
        """The analysis of ``robot`` with ``args`` (JSON-able, every argument that changes the
        result): from the memo, else from disk (``disk`` and :attr:`disk`), else ``compute()``
        (then written to disk)."""
        key, material = cache_key(robot, args)
        mem = (key, robot.name)
        with self._lock:
            if mem in self.memo:
                self.stats["memory"] += 1
                return self.memo[mem]
        use_disk = disk and self.disk
        path = self.folder / f"{key}.json"
        res = _load_cached(path, robot, key, material) if use_disk else None
        if res is not None:
            log.debug("PIW cache hit: %s (%s)", path, robot.name)
            self.stats["disk"] += 1
        else:
            res = compute()
            self.stats["computed"] += 1
            if use_disk:
                self._write(path, res, key, material)
        with self._lock:
            self.memo[mem] = res
        return res

    def _write(self, path: Path, res: PIWResult, key: str, material: dict) -> None:
        try:
            write_json_atomic(path, _piw_to_json(res, key, material))
            log.debug("PIW cache written: %s", path)
            _prune(path.parent, self.max_files)
        except (OSError, TypeError, ValueError) as exc:
            log.debug("PIW cache not written (%s): %s", exc, path)


_DEFAULT = PIWCache()


def default_cache() -> PIWCache:
    """The process' PIW cache (used when no cache is passed)."""
    return _DEFAULT
