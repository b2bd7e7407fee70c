"""The progress bar of a batch on stderr."""
from __future__ import annotations

import sys
import time


class Progress:
    """A one-line progress bar on ``stream`` (stderr): done / total, solved, failed, rate and ETA.

    Redraws in place (at most 10 times a second) when ``stream`` is a TTY; otherwise prints only the
    final line (:meth:`close`).  ``enabled=False`` prints nothing at all.
    """

    def __init__(self, total: int, *, stream=None, enabled: bool = True, tty: bool | None = None, width: int = 24):
        self.stream = stream if stream is not None else sys.stderr
        self.total = total
        self.enabled = enabled
        self.tty = (self.stream.isatty() if hasattr(self.stream, "isatty") else False) if tty is None else tty
        self.width = width
        self.solved = self.failed = self.resumed = 0
        self.t0 = time.monotonic()
        self._last = 0.0
        self._planned_done = 0

    def update(self, *, solved: int = 0, failed: int = 0, resumed: int = 0, known_failed: int = 0) -> None:
        """Count answers: ``solved`` / ``failed`` cases planned now, ``resumed`` cases found done on disk,
        ``known_failed`` failures found on disk (not planned again)."""
        self.solved += solved + resumed
        self.failed += failed + known_failed
        self.resumed += resumed + known_failed
        self._planned_done += solved + failed
        now = time.monotonic()
        if self.enabled and self.tty and (now - self._last > 0.1 or self.done >= self.total):
            self._last = now
            self.stream.write("\r" + self.line() + "\x1b[K")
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

    def line(self) -> str:
        frac = self.done / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        eta = self.eta_s()
        el = time.monotonic() - self.t0
        eta_s = "-" if eta is None else f"{int(eta) // 60}:{int(eta) % 60:02d}"
        rate = self._planned_done / el if el > 0 else 0.0
        return (f"batch [{'#' * fill}{'.' * (self.width - fill)}] {self.done}/{self.total}  solved {self.solved}"
                f"  failed {self.failed}" + (f"  resumed {self.resumed}" if self.resumed else "")
                + f"  {rate:.2f}/s  ETA {eta_s}")

    def close(self, note: str = "") -> None:
        if not self.enabled:
            return
        el = time.monotonic() - self.t0
        end = (f"batch done: {self.done}/{self.total}  solved {self.solved}  failed {self.failed}"
               f"  resumed {self.resumed}  in {el:.1f} s{note}")
        self.stream.write(("\r" + end + "\x1b[K\n") if self.tty else end + "\n")
        self.stream.flush()
