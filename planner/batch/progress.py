"""The progress of a batch on stderr: a tqdm bar on a terminal, plain lines when piped."""
from __future__ import annotations

import sys
import time

from tqdm import tqdm

__all__ = ["Progress", "PLAIN_EVERY_S"]

PLAIN_EVERY_S = 10.0     # [s] piped: a progress line at most this often (and at every 10 % done)


class Progress:
    """Done / total, solved, failed, resumed, rate and ETA of a batch on ``stream`` (stderr).

    On a terminal (``tty``, default: when ``stream`` is one) a tqdm bar with the counts as its
    postfix; piped (a log file, CI), one plain line per :data:`PLAIN_EVERY_S` or per tenth of
    the cases, whichever comes first, so a long batch is not silent; :meth:`close` prints the
    final line either way.  ``enabled=False`` prints nothing at all.
    """

    def __init__(self, total: int, *, stream=None, enabled: bool = True, tty: bool | None = None,
                 every_s: float = PLAIN_EVERY_S):
        self.stream = stream if stream is not None else sys.stderr
        self.total = total
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.every_s = every_s
        self.solved = self.failed = self.resumed = 0
        self.t0 = time.monotonic()
        self._planned_done = 0
        self._last_plain = self.t0
        self._last_tenth = 0
        self._bar = (tqdm(total=total, file=self.stream, desc="batch", unit="case", leave=False,
                          dynamic_ncols=True) if enabled and self.tty else None)

    def update(self, *, solved: int = 0, failed: int = 0, resumed: int = 0, known_failed: int = 0) -> None:
        """Count answers: ``solved`` / ``failed`` cases planned now, ``resumed`` cases found done on disk,
        ``known_failed`` failures found on disk (not planned again)."""
        n = solved + failed + resumed + known_failed
        self.solved += solved + resumed
        self.failed += failed + known_failed
        self.resumed += resumed + known_failed
        self._planned_done += solved + failed
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.set_postfix_str(self._counts(), refresh=False)
            self._bar.update(n)
            return
        now, tenth = time.monotonic(), (10 * self.done) // max(self.total, 1)
        if self.done < self.total and (now - self._last_plain >= self.every_s or tenth > self._last_tenth):
            self._last_plain, self._last_tenth = now, tenth
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    @property
    def done(self) -> int:
        return self.solved + self.failed

    def eta_s(self) -> float | None:
        """Remaining time [s] from the rate of the cases planned so far (None before the first)."""
        el = time.monotonic() - self.t0
        if self._planned_done == 0 or el <= 0:
            return None
        return (self.total - self.done) * el / self._planned_done

    def _counts(self) -> str:
        return (f"solved {self.solved}  failed {self.failed}"
                + (f"  resumed {self.resumed}" if self.resumed else ""))

    def line(self) -> str:
        """The plain progress line: ``batch 3/4 (75 %)  solved 2  failed 1 ...  0.50/s  ETA 0:02``."""
        el = time.monotonic() - self.t0
        eta = self.eta_s()
        eta_s = "-" if eta is None else f"{int(eta) // 60}:{int(eta) % 60:02d}"
        rate = self._planned_done / el if el > 0 else 0.0
        pct = 100 * self.done // self.total if self.total else 100
        return f"batch {self.done}/{self.total} ({pct} %)  {self._counts()}  {rate:.2f}/s  ETA {eta_s}"

    def close(self, note: str = "") -> None:
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.close()
        el = time.monotonic() - self.t0
        self.stream.write(f"batch done: {self.done}/{self.total}  solved {self.solved}  failed {self.failed}"
                          f"  resumed {self.resumed}  in {el:.1f} s{note}\n")
        self.stream.flush()
