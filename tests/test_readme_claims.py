"""The README's workspace figures are what the code computes: the PDW / PIW intervals it quotes
in its Analysis section are parsed from README.md and compared with
:func:`ffplan.planner.analysis.piw.planning_piw` (the README rounds to 1 mm)."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from ffplan.planner.analysis.piw import planning_piw
from ffplan.planner.model.robot import get_robot

README = Path(__file__).resolve().parents[1] / "README.md"
ROUND_TOL_M = 5e-4 + 1e-9      # the README's 3 decimals [m]
INTERVALS = r"((?:\[[0-9.]+, [0-9.]+\](?: ∪ )?)+)"


def _analysis_text() -> str:
    text = README.read_text(encoding="utf-8")
    start = text.index("### Analysis")
    return " ".join(text[start:text.index("\n### ", start + 1)].split())


def _parse(s: str) -> list[tuple[float, float]]:
    return [(float(a), float(b)) for a, b in re.findall(r"\[([0-9.]+), ([0-9.]+)\]", s)]


def _claims() -> dict:
    t = _analysis_text()
    full = re.search(r"`planar2` \(margin 0\.05 m, joints over \[−π, π\]\): PDW = " + INTERVALS
                     + r" m, PIW = " + INTERVALS, t)
    lim2 = re.search(r"With the URDF's ±170° limits \(what the planner uses\): PIW = " + INTERVALS, t)
    lim3 = re.search(r"`planar3` within its limits: PIW = " + INTERVALS, t)
    assert full and lim2 and lim3, "the README's PIW sentences changed: update this test with them"
    return {("planar2", False, "pdw"): _parse(full.group(1)), ("planar2", False, "piw"): _parse(full.group(2)),
            ("planar2", True, "piw"): _parse(lim2.group(1)), ("planar3", True, "piw"): _parse(lim3.group(1))}


CLAIMS = _claims()


@pytest.mark.parametrize("key", sorted(CLAIMS, key=str), ids=lambda k: f"{k[0]}-{'limits' if k[1] else 'full'}-{k[2]}")
def test_readme_intervals_are_the_computed_ones(key):
    name, limits, kind = key
    P = planning_piw(get_robot(name), problem_limits=limits)
    got = P.pdw_intervals if kind == "pdw" else P.piw_intervals
    want = CLAIMS[key]
    assert len(got) == len(want), (got, want)
    for (a, b), (c, d) in zip(got, want):
        assert abs(a - c) <= ROUND_TOL_M and abs(b - d) <= ROUND_TOL_M, (got, want)
