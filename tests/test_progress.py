"""ffplan.planner.batch.progress: a tqdm bar on a terminal, plain lines when piped, a final line."""
from __future__ import annotations

import io

from ffplan.planner.batch.progress import Progress


def test_terminal_bar_counts_and_final_line():
    buf = io.StringIO()
    p = Progress(4, stream=buf, tty=True)
    p.update(resumed=1)
    p.update(solved=1)
    p.update(failed=1)
    assert p.done == 3
    line = p.line()
    assert "3/4" in line and "solved 2" in line and "failed 1" in line and "resumed 1" in line and "ETA" in line
    eta = p.eta_s()
    assert eta is not None and eta >= 0
    p.close()
    assert buf.getvalue().endswith("\n") and "batch done: 3/4" in buf.getvalue()


def test_piped_progress_prints_a_line_per_tenth_and_a_final_line():
    plain = io.StringIO()
    q = Progress(20, stream=plain, tty=False, every_s=1e9)     # only the tenths
    for _ in range(20):
        q.update(solved=1)
    lines = plain.getvalue().splitlines()
    assert len(lines) == 9 and lines[0].startswith("batch 2/20 (10 %)") and "\r" not in plain.getvalue()
    q.close()
    assert plain.getvalue().splitlines()[-1].startswith("batch done: 20/20  solved 20")


def test_piped_progress_prints_on_a_timer_too():
    plain = io.StringIO()
    q = Progress(1000, stream=plain, tty=False, every_s=0.0)
    q.update(solved=1)
    q.update(failed=1)
    assert plain.getvalue().splitlines() == [ln for ln in plain.getvalue().splitlines() if ln.startswith("batch ")]
    assert len(plain.getvalue().splitlines()) == 2 and "failed 1" in plain.getvalue().splitlines()[1]


def test_disabled_prints_nothing():
    off = io.StringIO()
    p = Progress(2, stream=off, enabled=False)
    p.update(solved=2)
    p.close()
    assert off.getvalue() == ""
