"""The output folder of a batch: file names, the folder lock, stale temporaries.

Layout of an output folder ``DIR``::

    DIR/<case id>.plan.json     one per solved case (plan JSON ffplan/plan@1, extra.batch names the case)
    DIR/<case id>.error.json    one per failed case (schema ffplan/batch-error@1)
    DIR/summary.csv             one row per case of the last run
    DIR/summary.json            the summary (also printed by ``ffplan batch --json``)
    DIR/batch-settings.json     the settings the cases were planned with (:mod:`ffplan.planner.batch.settings`)
    DIR/.batch.lock             held (flock) while a batch writes to DIR

Every file is written atomically (temporary file in ``DIR``, fsync, rename:
:func:`ffplan.planner.results.plan.write_json_atomic`), so a reader -- or a rerun after Ctrl-C or
SIGKILL -- never sees a partial file; stale temporaries of a killed run are removed by the next
run, which holds the lock.
"""
from __future__ import annotations

import fcntl
import logging
import os
from pathlib import Path

from ffplan.planner.errors import InvalidRequestError

log = logging.getLogger(__name__)

ERROR_SCHEMA = "ffplan/batch-error@1"
PLAN_SUFFIX = ".plan.json"
ERROR_SUFFIX = ".error.json"
LOCK_NAME = ".batch.lock"


def plan_path(out: Path, cid: str) -> Path:
    """``DIR/<case id>.plan.json``."""
    return out / f"{cid}{PLAN_SUFFIX}"


def error_path(out: Path, cid: str) -> Path:
    """``DIR/<case id>.error.json``."""
    return out / f"{cid}{ERROR_SUFFIX}"


def unlink_if_there(p: Path) -> None:
    """Remove ``p``; nothing happens when it does not exist."""
    try:
        p.unlink()
    except FileNotFoundError:
        pass


class DirLock:
    """Exclusive ``flock`` on ``DIR/.batch.lock`` (released by the kernel if the process dies).

    Raises (on enter):
        InvalidRequestError: another batch holds the lock (field ``out``).
    """

    def __init__(self, out: Path):
        self.path = out / LOCK_NAME
        self.fd: int | None = None

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            os.close(self.fd)
            self.fd = None
            raise InvalidRequestError(f"another batch is writing to {self.path.parent}", field="out",
                                      value=str(self.path.parent), hint="wait for it or choose another --out") from exc
        os.ftruncate(self.fd, 0)
        os.write(self.fd, f"{os.getpid()}\n".encode())
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None


def remove_stale_temporaries(out: Path) -> int:
    """Delete ``.*.tmp`` files left by a killed run (call only while holding :class:`DirLock`)."""
    n = 0
    for p in out.glob(".*.tmp"):
        try:
            p.unlink()
            n += 1
        except OSError:
            pass
    if n:
        log.info("removed %d stale temporary file(s) in %s", n, out)
    return n
