"""ffplan.planner.cli.progress: stage lines when piped, a tqdm bar on a terminal, quiet when quick."""
from __future__ import annotations

import io

import pytest

from ffplan.planner.cli.progress import Stages


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_once_past_the_delay():
    buf = io.StringIO()
    with Stages("analyze", total=2, stream=buf, delay_s=0.0) as st:
        with st.stage("loading robot planar2"):
            pass
        with st.stage("piw figure of planar2"):
            st.note("singular set")
    lines = buf.getvalue().splitlines()
    assert lines[0] == "ffplan analyze: [1/2] loading robot planar2 ..."
    assert lines[1].startswith("ffplan analyze: [1/2] done in ") and "elapsed" in lines[1]
    assert lines[2] == "ffplan analyze: [2/2] piw figure of planar2 ..."
    assert lines[3] == "ffplan analyze: singular set"
    assert lines[4].startswith("ffplan analyze: [2/2] done in ")
    assert len(lines) == 5 and "\r" not in buf.getvalue()


def test_quick_work_and_disabled_stages_write_nothing():
    for kw in ({"delay_s": 1e9}, {"delay_s": 0.0, "enabled": False}):
        buf = Tty()
        with Stages("plan", total=1, stream=buf, **kw) as st:
            with st.stage("planning"):
                st.note("x")
        assert buf.getvalue() == "", kw


def test_a_failed_stage_says_stopped_and_the_error_propagates():
    buf = io.StringIO()
    with pytest.raises(ValueError):
        with Stages("simulate", stream=buf, delay_s=0.0) as st:
            with st.stage("flying"):
                raise ValueError("boom")
    lines = buf.getvalue().splitlines()
    assert lines[0] == "ffplan simulate: [1] flying ..." and lines[1].startswith("ffplan simulate: [1] stopped in ")


def test_terminal_gets_a_bar():
    buf = Tty()
    with Stages("plan", total=3, stream=buf, delay_s=0.0) as st:
        for what in ("loading", "planning", "figure"):
            with st.stage(what):
                pass
    out = buf.getvalue()
    assert "\r" in out and "ffplan plan: 3/3 stages" in out and ", figure" in out
    assert "[1/3]" not in out                       # no plain lines on a terminal
    assert out.endswith("\n")
