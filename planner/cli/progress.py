"""Stage progress of long commands on stderr: a tqdm bar on a terminal, plain lines when piped.

The library never prints; a command wraps each of its long calls in :meth:`Stages.stage` (and
may pass :meth:`Stages.note` as a callback to work that reports its own steps)::

    st = Stages("analyze", total=2)
    with st.stage("singular set of planar2"):
        ...
    with st.stage("figure"):
        ...
    st.close()

On a terminal the bar shows the stage, its number out of ``total``, the elapsed time and tqdm's
ETA from the stages done so far; a ticker thread redraws it while a blocking call runs.  Piped,
each stage prints one line when it starts and one when it ends, with the elapsed times.
"""
from __future__ import annotations

import shutil
import sys
import threading
import time
from contextlib import contextmanager

from tqdm import tqdm

__all__ = ["Stages"]

REDRAW_S = 0.5      # [s] terminal redraw period while a stage blocks
DELAY_S = 2.0       # [s] nothing is shown for work shorter than this (quick commands and errors stay quiet)


class Stages:
    """Reports the stages of one command.

    Nothing is written until the command has run :data:`DELAY_S`: then a bar (terminal) or a
    line per stage (piped): ``ffplan plan: [2/3] planning planar3-reach ...`` when a stage is
    still running after the delay or starts after it, and ``ffplan plan: [2/3] done in 10.1 s
    (elapsed 13.1 s)`` when it ends.

    Args:
        command: the sub-command name, prefixed to each plain line (``ffplan analyze: ...``).
        total: the number of stages when known (the bar's length and the ETA); None: unknown.
        stream: where to write (default ``sys.stderr``).
        tty: draw a bar (default: when ``stream`` is a terminal).
        enabled: False writes nothing.
        delay_s: the quiet start [s].
    """

    def __init__(self, command: str, total: int | None = None, *, stream=None, tty: bool | None = None,
                 enabled: bool = True, delay_s: float = DELAY_S):
        self.command, self.total, self.delay_s = command, total, delay_s
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.enabled = enabled
        self.done = 0
        self.t0 = time.perf_counter()
        self._bar = None
        self._what: str | None = None        # the running stage
        self._shown = False                  # its start line was written
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ticker = None
        if enabled:
            self._ticker = threading.Thread(target=self._tick, daemon=True)
            self._ticker.start()

    def _visible(self) -> bool:
        return time.perf_counter() - self.t0 >= self.delay_s

    def _open_bar(self) -> None:
        size = shutil.get_terminal_size()
        fmt = ("{desc}: {n_fmt}/{total_fmt} stages |{bar}| {elapsed}<{remaining}{postfix}" if self.total
               else "{desc}: {n_fmt} stages, {elapsed}{postfix}")
        # a pty that reports a 0 x 0 size would hide the bar: 80 x 24 then
        self._bar = tqdm(total=self.total, initial=self.done, file=self.stream,
                         desc=f"ffplan {self.command}", leave=True, bar_format=fmt,
                         ncols=size.columns, nrows=size.lines)
        self._bar.start_t -= time.perf_counter() - self.t0       # elapsed since the command started

    def _show(self) -> None:
        """Make the running stage visible (lock held, past the delay)."""
        if self.tty:
            if self._bar is None:
                self._open_bar()
            if self._what is not None:
                self._bar.set_postfix_str(self._what, refresh=False)
            self._bar.refresh()
        elif self._what is not None and not self._shown:
            self._line(f"{self._count()}{self._what} ...")
            self._shown = True

    def _tick(self) -> None:
        while not self._stop.wait(REDRAW_S):
            with self._lock:
                if self._visible():
                    self._show()

    def _line(self, text: str) -> None:
        print(f"ffplan {self.command}: {text}", file=self.stream, flush=True)

    def _count(self) -> str:
        return f"[{self.done + 1}/{self.total}] " if self.total else f"[{self.done + 1}] "

    @contextmanager
    def stage(self, what: str):
        """Report ``what`` while the block runs, then its duration [s]."""
        if not self.enabled:
            yield self
            return
        t = time.perf_counter()
        with self._lock:
            self._what, self._shown = what, False
            if self._visible():
                self._show()
        ok = False
        try:
            yield self
            ok = True
        finally:
            with self._lock:
                if self._shown:
                    self._line(f"{self._count()}{'done' if ok else 'stopped'} in "
                               f"{time.perf_counter() - t:.1f} s (elapsed "
                               f"{time.perf_counter() - self.t0:.1f} s)")
                self.done += 1
                self._what = None
                if self._bar is not None:
                    self._bar.update(1)

    def note(self, text: str) -> None:
        """A message during a stage (the bar's postfix, or a plain line), once past the delay."""
        if not self.enabled:
            return
        with self._lock:
            if not self._visible():
                return
            if self.tty:
                self._what = text
                self._show()
            else:
                self._line(text)

    def close(self) -> None:
        """Stop the ticker and close the bar (idempotent)."""
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=2 * REDRAW_S)
            self._ticker = None
        with self._lock:
            if self._bar is not None:
                self._bar.close()
                self._bar = None

    def __enter__(self) -> "Stages":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
