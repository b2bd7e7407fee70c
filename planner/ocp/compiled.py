"""Optional C compilation of the per-interval derivative functions, cached on disk.

The NLP's cost is the evaluation of a few SX functions of *one* interval (the
Hessian block of the Lagrangian, the constraint Jacobian block; see
:mod:`ffplan.planner.ocp.gauss`), mapped over the intervals.  CasADi's SX
virtual machine evaluates them; generated C code compiled by the system's C
compiler evaluates the same instructions faster.  Compiling the whole NLP
takes far too long per request; one interval function compiles in seconds to
tens of seconds, once per machine: the shared library is kept under
:func:`cache_dir` named by a hash of the generated C source, the compiler and
its flags, so a changed expression compiles anew and an unchanged one is loaded.

What is compiled: the interval function (with its adjoint ``adj1_``, which
nlpsol's ``lam_p`` gradient uses) and the interval Hessian, Jacobian and
gradient blocks (:mod:`ffplan.planner.ocp.gauss`).  The flags are ``-O0``:
higher optimisation levels make gcc take minutes on one large interval
Hessian function for a modest speed-up.

Modes (``FFPLAN_JIT``, or :func:`set_mode`):

- ``auto`` (the default, also when the variable is unset): compile where a C compiler is on the
  PATH, *in the background*.  A library already in the cache is loaded; a missing one is
  compiled by a detached process (:func:`start_background`: niced, one compile at a time per
  cache folder, it outlives the process that asked for it) while CasADi's VM evaluates the
  derivatives, so the first plan of a structure never waits for gcc.  The plan pipeline's
  build cache swaps the compiled functions in once they are on disk
  (:func:`ffplan.planner.ocp.gauss.with_compiled`).  No compiler: the VM, logged once.
- ``1`` (``true``, ``yes``, ``on``): compile now and wait; when no compiler is found or it fails,
  :func:`compile_function` raises :class:`JitError` (no silent fallback).  Benchmarks of
  compiled solves use it.
- ``0`` (anything else): off.

A library is named by a hash of the function's serialisation, the compiler, its flags and
CasADi's version, so a changed expression compiles anew and an unchanged one is loaded.  The
path used (``"vm"``, the libraries, or the libraries being compiled) is reported by the
transcription (``Transcription.info["derivatives"]``) and in ``plan.extra``.
"""
from __future__ import annotations

import argparse
import fcntl
import hashlib
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time

import casadi as ca

from ffplan.planner.cache import cache_dir as cache_folder
from ffplan.planner.errors import SolverFailedError

__all__ = ["JitError", "set_mode", "mode", "enabled", "cache_dir", "compiler", "compile_function",
           "generate_source", "library_path", "library_of", "build_library", "start_background", "failed",
           "pending", "wait_pending", "DEFAULT_FLAGS", "DEFAULT_MODE", "STALE_S"]

log = logging.getLogger(__name__)

DEFAULT_FLAGS = ("-O0", "-fPIC", "-shared")   # -O0: see the module docstring
DEFAULT_MODE = "auto"            # FFPLAN_JIT when the variable is unset
STALE_S = 3600.0                 # [s] a background compile's job file older than this is retried
_MODE = {"jit": None}            # None: from the environment
_LOGGED = {"vm": False, "cc": False}   # the auto mode's choice is logged once per process
_FAILED_LOGGED: set[str] = set()
_PENDING: dict[str, subprocess.Popen] = {}   # library -> the background compile this process started


class JitError(SolverFailedError):
    """Compilation of an interval function was asked for and failed (no compiler, error)."""


def set_mode(jit: bool | None) -> None:
    """Force compilation now (``True``) or off (``False``); ``None``: follow ``FFPLAN_JIT``."""
    _MODE["jit"] = jit


def mode() -> str:
    """``"now"``, ``"background"`` or ``"off"``: :func:`set_mode`, else ``FFPLAN_JIT`` (default
    :data:`DEFAULT_MODE`; see the module docstring)."""
    if _MODE["jit"] is not None:
        return "now" if _MODE["jit"] else "off"
    v = os.environ.get("FFPLAN_JIT", DEFAULT_MODE).strip().lower()
    if v == "auto":
        cc = compiler()
        if cc is None and not _LOGGED["vm"]:
            _LOGGED["vm"] = True
            log.warning("FFPLAN_JIT=auto: no C compiler (CC, cc, gcc, clang) on the PATH; "
                        "CasADi's VM evaluates the derivatives (slower solves)")
        elif cc is not None and not _LOGGED["cc"]:
            _LOGGED["cc"] = True
            log.info("FFPLAN_JIT=auto: compiling the interval derivatives with %s "
                     "(in the background)", cc)
        return "off" if cc is None else "background"
    return "now" if v in ("1", "true", "yes", "on") else "off"


def enabled() -> bool:
    """Whether interval functions are compiled (now or in the background): :func:`mode`."""
    return mode() != "off"


def cache_dir() -> str:
    """Directory of compiled libraries: ``FFPLAN_JIT_DIR``, else ``$FFPLAN_CACHE_DIR/jit`` (the
    project's cache folder, as the PIW cache), else ``~/.cache/ffplan/jit``."""
    d = str(cache_folder("jit"))
    os.makedirs(d, exist_ok=True)
    return d


def compiler() -> str | None:
    """The C compiler used (``CC`` or the first of cc, gcc, clang on the PATH)."""
    cc = os.environ.get("CC")
    if cc and shutil.which(cc):
        return shutil.which(cc)
    for c in ("cc", "gcc", "clang"):
        p = shutil.which(c)
        if p:
            return p
    return None


def generate_source(f: ca.Function, folder: str, with_reverse: bool = False) -> str:
    """Write the C source of ``f`` (and of ``f.reverse(1)``) into ``folder``; its path."""
    cg = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False})
    cg.add(f)
    if with_reverse:
        cg.add(f.reverse(1))
    cg.generate(folder + os.sep)
    return os.path.join(folder, f"{f.name()}.c")


def library_path(name: str, code: bytes, cc: str, flags) -> str:
    """The cached library of a function whose serialisation (or source) is ``code``: named by a
    hash of it, the compiler, the flags and CasADi's version."""
    key = hashlib.sha256(code + repr((os.path.basename(cc), tuple(flags),
                                      ca.__version__)).encode()).hexdigest()[:20]
    return os.path.join(cache_dir(), f"{name}-{key}.so")


def build_library(src: str, lib: str, cc: str, flags) -> None:
    """Compile ``src`` into the shared library ``lib`` (written atomically).

    Raises:
        JitError: the compiler failed.
    """
    out = f"{lib}.{os.getpid()}.tmp"       # same directory: an atomic rename
    log.info("compiling %s (%d kB of C) with %s %s", os.path.basename(src),
             os.path.getsize(src) // 1024, cc, " ".join(flags))
    r = subprocess.run([cc, *flags, src, "-o", out, "-lm"], capture_output=True, text=True)
    if r.returncode != 0:
        raise JitError(f"compiling {os.path.basename(src)} failed: {r.stderr.strip()[:300]}",
                       field="FFPLAN_JIT", value="1", allowed="FFPLAN_JIT=0")
    os.replace(out, lib)


def library_of(f: ca.Function, cc: str, flags=DEFAULT_FLAGS, with_reverse: bool = False) -> str:
    """The cached library of ``f`` (:func:`library_path` of its serialisation)."""
    code = f.serialize().encode() + (b"+reverse" if with_reverse else b"")
    return library_path(f.name(), code, cc, flags)


def compile_function(f: ca.Function, flags=DEFAULT_FLAGS, with_reverse: bool = False,
                     wait: bool = True) -> tuple[ca.Function | None, dict]:
    """``f`` as a compiled external function, and ``{"path", "compiled_now", "compile_s"}``.

    ``with_reverse``: the library also holds ``f.reverse(1)`` (CasADi's ``adj1_<name>``),
    which the external function then uses for reverse-mode derivatives (one adjoint
    direction; nothing else is differentiable).  ``wait=False``: a library not yet in the
    cache is compiled by :func:`start_background` and ``(None, {"path", "pending": True})`` is
    returned (``"failed"``: a message, when an earlier background compile of it failed).

    Raises:
        JitError: no C compiler, or (``wait``) the compiler failed.
    """
    cc = compiler()
    if cc is None:
        raise JitError("FFPLAN_JIT asks for compiled interval functions but no C compiler "
                       "(CC, cc, gcc, clang) is on the PATH", field="FFPLAN_JIT", value="1",
                       allowed="a C compiler on the PATH, or FFPLAN_JIT=0")
    name, t0 = f.name(), time.perf_counter()
    lib = library_of(f, cc, flags, with_reverse)
    compiled_now = not os.path.exists(lib)
    if compiled_now and not wait:
        why = failed(lib)
        if why is None:
            start_background(f, lib, cc, flags, with_reverse)
        return None, {"path": lib, "pending": why is None, "failed": why}
    if compiled_now:
        with tempfile.TemporaryDirectory(prefix="ffplan-jit-") as tmp:
            build_library(generate_source(f, tmp, with_reverse), lib, cc, flags)
    dt = time.perf_counter() - t0
    ext = ca.external(name, lib)
    log.info("%s: compiled library %s (%s, %.1f s)", name, lib,
             "compiled now" if compiled_now else "from the cache", dt)
    return ext, {"path": lib, "compiled_now": compiled_now, "compile_s": dt}


def _job_path(lib: str) -> str:
    return lib[:-len(".so")] + ".casadi"


def failed(lib: str) -> str | None:
    """The error of an earlier background compile of ``lib`` (logged once), else None.  Delete
    the ``.err`` file beside it to try again."""
    err = lib + ".err"
    if not os.path.exists(err):
        return None
    with open(err) as fh:
        why = fh.read().strip()[:300]
    if lib not in _FAILED_LOGGED:
        _FAILED_LOGGED.add(lib)
        log.warning("the background compile of %s failed (%s): CasADi's VM evaluates it; "
                    "FFPLAN_JIT=1 compiles in the foreground and raises the error", lib, why)
    return why


def start_background(f: ca.Function, lib: str, cc: str, flags=DEFAULT_FLAGS,
                     with_reverse: bool = False) -> bool:
    """Compile ``f`` into ``lib`` in a detached, niced process (this module's ``main``); False
    when a compile of ``lib`` is already under way (its job file is younger than
    :data:`STALE_S`).  The job file (``f`` serialised) is removed when the compile ends; a
    failure leaves ``lib + ".err"``."""
    job = _job_path(lib)
    proc = _PENDING.get(lib)
    if proc is not None and proc.poll() is None:
        return False
    if os.path.exists(job) and time.time() - os.path.getmtime(job) < STALE_S:
        return False
    tmp = f"{job}.{os.getpid()}.tmp"
    with open(tmp, "w") as fh:
        fh.write(f.serialize())
    os.replace(tmp, job)
    cmd = [sys.executable, "-m", __name__, job, lib, "--cc", cc, "--flags", " ".join(flags)]
    if with_reverse:
        cmd.append("--with-reverse")
    _PENDING[lib] = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, start_new_session=True)
    log.info("%s: compiling in the background (process %d) into %s; CasADi's VM evaluates it "
             "meanwhile", f.name(), _PENDING[lib].pid, lib)
    return True


def pending() -> list[str]:
    """Libraries whose background compile, started by this process, is still running."""
    return [lib for lib, proc in _PENDING.items() if proc.poll() is None]


def wait_pending(timeout: float | None = None) -> bool:
    """Wait for the background compiles this process started; True when all have ended."""
    end = None if timeout is None else time.monotonic() + timeout
    for proc in list(_PENDING.values()):
        try:
            proc.wait(None if end is None else max(0.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            return False
    return True


def _run_job(job: str, lib: str, cc: str, flags, with_reverse: bool) -> None:
    """The background compile: one at a time per cache folder (a lock file beside ``lib``)."""
    with open(os.path.join(os.path.dirname(lib), "compile.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not os.path.exists(lib):
                with open(job) as fh:
                    f = ca.Function.deserialize(fh.read())
                with tempfile.TemporaryDirectory(prefix="ffplan-jit-") as tmp:
                    build_library(generate_source(f, tmp, with_reverse), lib, cc, flags)
        except Exception as exc:      # any failure is recorded for the parent, which logs it
            with open(lib + ".err", "w") as fh:
                fh.write(f"{type(exc).__name__}: {exc}")
            raise
        finally:
            if os.path.exists(job):
                os.remove(job)


def main(argv: list[str] | None = None) -> None:
    """``python -m ffplan.planner.ocp.compiled JOB LIB --cc CC --flags "..." [--with-reverse]``:
    the background compile :func:`start_background` runs."""
    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("job")
    ap.add_argument("lib")
    ap.add_argument("--cc", required=True)
    ap.add_argument("--flags", default=" ".join(DEFAULT_FLAGS))
    ap.add_argument("--with-reverse", action="store_true")
    a = ap.parse_args(argv)
    os.nice(10)
    _run_job(a.job, a.lib, a.cc, tuple(a.flags.split()), a.with_reverse)


if __name__ == "__main__":
    main()
