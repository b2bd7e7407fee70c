"""The planning PIW analyses shipped with ffplan: ``python -m ffplan.planner.planning.piw_shipped``.

A first plan on a fresh machine would spend seconds on the PIW analysis of its robot
(:func:`ffplan.planner.analysis.piw.planning_piw`).  The analysis is deterministic (seeded), so
the analyses that the shipped problems need are generated once and shipped as package data
in :data:`~ffplan.planner.analysis.piw_cache.SHIPPED_DIR` (``problems/piw/``), where
:class:`~ffplan.planner.analysis.piw_cache.PIWCache` finds them after a miss in its own folder.

Run this module after a change to the analysis code, a robot or the planning margin: their
hash is part of the key, so a stale file is simply not found (the analysis is then computed
at plan time, as before), and tests/test_piw_shipped.py fails until the files are made anew.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
from pathlib import Path

from ffplan.planner.analysis.piw import planning_piw
from ffplan.planner.analysis.piw_cache import SHIPPED_DIR, PIWCache, shipped_key
from ffplan.planner.planning.pipeline import needs_piw
from ffplan.planner.problem.loading import list_problems, load_problem
from ffplan.planner.results.plan import write_json_atomic

__all__ = ["needed", "write_shipped", "main"]

log = logging.getLogger(__name__)


def needed() -> list[tuple[str, bool]]:
    """``(problem name, limits.joint)`` of one shipped problem per planning analysis the shipped
    problems use (those the plan's set-up analyses, :func:`ffplan.planner.planning.pipeline.needs_piw`)."""
    out, seen = [], set()
    for name, _ in list_problems():
        pr = load_problem(name)
        robot = pr.robot_model()
        if not needs_piw(pr):
            continue
        key = (robot.name, bool(pr.limits.joint))
        if key not in seen:
            seen.add(key)
            out.append((name, bool(pr.limits.joint)))
    return out


def write_shipped(folder: Path = SHIPPED_DIR) -> list[Path]:
    """Compute the :func:`needed` analyses and write them into ``folder`` (its old files are
    removed first). Returns the files written."""
    made = []
    with tempfile.TemporaryDirectory(prefix="ffplan-piw-") as tmp:
        cache = PIWCache(tmp, shipped=False)
        for name, joint in needed():               # all computed before the folder is touched
            robot = load_problem(name).robot_model()
            planning_piw(robot, joint, cache=cache)
            log.info("analysed %s (%s)", robot.name, name)
        for f in sorted(Path(tmp).glob("*.json")):
            d = json.loads(f.read_text())
            d["key"] = shipped_key(d["key_material"])
            made.append(d)
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.json"):
        old.unlink()
    written = []
    for d in made:
        path = folder / f"{d['key']}.json"
        write_json_atomic(path, d)
        log.info("shipped PIW analysis: %s (%s)", path.name, d["key_material"]["args"])
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folder", type=Path, default=SHIPPED_DIR, help="where to write (default: %(default)s)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    files = write_shipped(args.folder)
    log.info("%d analyses written to %s", len(files), args.folder)
    return 0


if __name__ == "__main__":
    sys.exit(main())
