"""ffplan.planner.batch.progress: the progress bar (TTY redraws, plain final line, disabled)."""
from __future__ import annotations

import io

from ffplan.planner.batch.progress import Progress


def test_progress_bar_tty_and_plain():
    buf = io.StringIO()
    p = Progress(4, stream=buf, tty=True)
    p.update(resumed=1)
    p._last = 0.0
    p.update(solved=1)
    p._last = 0.0
    p.update(failed=1)
    assert "\r" in buf.getvalue()
    line = p.line()
    assert "3/4" in line and "solved 2" in line and "failed 1" in line and "resumed 1" in line and "ETA" in line
    eta = p.eta_s()
    assert eta is not None and eta >= 0
    p.close()
    assert buf.getvalue().endswith("\n") and "batch done: 3/4" in buf.getvalue()
    plain = io.StringIO()
    q = Progress(3, stream=plain, tty=False)
    for _ in range(3):
        q.update(solved=1)
    assert plain.getvalue() == ""                      # quiet when not a TTY ...
    q.close()
    assert plain.getvalue().count("\n") == 1 and "solved 3" in plain.getvalue()   # ... except a final line
    off = io.StringIO()
    Progress(1, stream=off, enabled=False).close()
    assert off.getvalue() == ""
