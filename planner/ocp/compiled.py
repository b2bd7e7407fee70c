"""Optional C compilation of the per-interval derivative functions, cached on disk.

The NLP's cost is the evaluation of a few SX functions of *one* interval (the
Hessian block of the Lagrangian, the constraint Jacobian block; see
:mod:`ffplan.planner.ocp.gauss`), mapped over the intervals.  CasADi's SX
virtual machine evaluates them; generated C code compiled by the system's C
compiler evaluates the same instructions faster.  Compiling the whole NLP
takes far too long per request; one interval function compiles in seconds to
minutes, once per machine: the shared library is kept under :func:`cache_dir`.

What is compiled: the interval function (with its adjoint ``adj1_``, which
nlpsol's ``lam_p`` gradient uses) and the interval Hessian, Jacobian and
gradient blocks (:mod:`ffplan.planner.ocp.gauss`), at the optimisation levels of
:data:`LEVELS`: ``-O0`` compiles quickly, ``-O1`` takes gcc minutes on the largest interval
Hessians and evaluates faster (docs/benchmarks.md).

Modes (``FFPLAN_JIT``, or :func:`set_mode`):

- ``auto`` (the default, also when the variable is unset): compile where a C compiler is on the
  PATH, *in the background*.  The best level already in the cache is loaded; the better
  ones are compiled by a detached process (:func:`start_background`: niced, one compile at a
  time per cache folder, it outlives the process that asked for it, each level in turn)
  while CasADi's VM (or the lower level) evaluates the derivatives, so no plan waits for gcc.
  The plan pipeline's build cache swaps each level in once it is on disk
  (:func:`ffplan.planner.ocp.gauss.with_compiled`).  No compiler: the VM, logged once.
- ``1`` (``true``, ``yes``, ``on``): compile the best level (:data:`DEFAULT_FLAGS`) now and
  wait; when no compiler is found or it fails,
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
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import casadi as ca

from ffplan.planner.cache import cache_dir as cache_folder
from ffplan.planner.errors import SolverFailedError

__all__ = ["JitError", "set_mode", "mode", "enabled", "cache_dir", "compiler", "compile_function",
           "load_library", "best_available", "generate_source", "library_path", "library_of", "build_library",
           "start_background", "under_way", "jobs_under_way", "failed", "pending", "wait_pending",
           "stop_pending", "LEVELS", "DEFAULT_FLAGS", "DEFAULT_MODE", "RETRY_S"]

log = logging.getLogger(__name__)

# background compiles: -O0 first (seconds to a minute for the largest interval Hessian), then
# -O1 (minutes; its derivatives evaluate 2-3x faster); FFPLAN_JIT=1 compiles the last level
LEVELS = (("-O0", "-fPIC", "-shared"), ("-O1", "-fPIC", "-shared"))
DEFAULT_FLAGS = LEVELS[-1]
DEFAULT_MODE = "auto"            # FFPLAN_JIT when the variable is unset
RETRY_S = 3600.0                 # [s] a failed background compile is tried again after this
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
        if os.path.exists(out):
            os.remove(out)
        err = JitError(f"compiling {os.path.basename(src)} failed (exit {r.returncode}): "
                       f"{r.stderr.strip()[:300]}", field="FFPLAN_JIT",
                       value=os.environ.get("FFPLAN_JIT", DEFAULT_MODE), allowed="FFPLAN_JIT=0")
        err.returncode = r.returncode
        raise err
    os.replace(out, lib)


def _digest(f: ca.Function) -> bytes:
    """SHA-256 of ``f.serialize()``, kept on ``f`` (a spatial interval Hessian takes ~0.5 s to
    serialise, and each of its libraries is named from it)."""
    d = getattr(f, "_ffplan_digest", None)
    if d is None:
        d = hashlib.sha256(f.serialize().encode()).digest()
        f._ffplan_digest = d
    return d


def library_of(f: ca.Function, cc: str, flags=DEFAULT_FLAGS, with_reverse: bool = False) -> str:
    """The cached library of ``f`` (:func:`library_path` of a digest of its serialisation)."""
    return library_path(f.name(), _digest(f) + (b"+reverse" if with_reverse else b""), cc, flags)


def compile_function(f: ca.Function, flags=None, with_reverse: bool = False
                     ) -> tuple[ca.Function, dict]:
    """``f`` as a compiled external function, and ``{"path", "compiled_now", "compile_s"}``:
    loaded from the cache, else compiled now.

    ``with_reverse``: the library also holds ``f.reverse(1)`` (CasADi's ``adj1_<name>``),
    which the external function then uses for reverse-mode derivatives (one adjoint
    direction; nothing else is differentiable).  ``flags``: default :data:`DEFAULT_FLAGS`.

    Raises:
        JitError: no C compiler, or the compiler failed.
    """
    cc = _compiler_or_raise()
    name, t0 = f.name(), time.perf_counter()
    flags = DEFAULT_FLAGS if flags is None else tuple(flags)
    lib = library_of(f, cc, flags, with_reverse)
    compiled_now = not os.path.exists(lib)
    if compiled_now:
        with tempfile.TemporaryDirectory(prefix="ffplan-jit-") as tmp:
            build_library(generate_source(f, tmp, with_reverse), lib, cc, flags)
    dt = time.perf_counter() - t0
    ext = _external(name, lib)
    if ext is None:
        raise JitError(f"the compiled library {lib} cannot be loaded ({failed(lib)})",
                       field="FFPLAN_JIT", value=os.environ.get("FFPLAN_JIT", DEFAULT_MODE),
                       allowed=f"FFPLAN_JIT=0, or delete {lib}")
    log.info("%s: compiled library %s (%s, %.1f s)", name, lib,
             "compiled now" if compiled_now else "from the cache", dt)
    return ext, {"path": lib, "compiled_now": compiled_now, "compile_s": dt}


def _compiler_or_raise() -> str:
    cc = compiler()
    if cc is None:
        raise JitError("FFPLAN_JIT asks for compiled interval functions but no C compiler "
                       "(CC, cc, gcc, clang) is on the PATH", field="FFPLAN_JIT", value="1",
                       allowed="a C compiler on the PATH, or FFPLAN_JIT=0")
    return cc


def _external(name: str, lib: str) -> ca.Function | None:
    """The external function of ``lib``, or None (and a ``.err`` beside it) when it cannot be
    loaded (a broken library, or one built for another machine)."""
    try:
        return ca.external(name, lib)
    except RuntimeError as exc:
        _record_failure(lib, f"cannot load: {str(exc).splitlines()[0][:200] if str(exc) else exc}")
        return None


def load_library(f: ca.Function, flags=None, with_reverse: bool = False
                 ) -> tuple[ca.Function | None, str]:
    """``(external function or None, library path)``: ``f``'s library if it is on disk and loads."""
    flags = DEFAULT_FLAGS if flags is None else tuple(flags)
    lib = library_of(f, _compiler_or_raise(), flags, with_reverse)
    return (_external(f.name(), lib) if os.path.exists(lib) else None), lib


def best_available(functions, above: int = -1) -> tuple[tuple | None, list]:
    """The best compiled level of a group of functions (``[(f, with_reverse)]``) above
    ``LEVELS[above]``: ``(index, flags, external functions, libraries)`` of the best level whose
    libraries are all on disk and load, or None; and the better levels still missing
    (``[(index, flags, libraries)]``, worst first; levels that failed are left out), whose
    compiles are started in the background (:func:`start_background` leaves out those on disk
    or under way, so a compile that died is started again)."""
    cc = _compiler_or_raise()
    best, missing = None, []
    for i in reversed(range(above + 1, len(LEVELS))):
        flags = LEVELS[i]
        libs = [library_of(f, cc, flags, rev) for f, rev in functions]
        if all(os.path.exists(lib) for lib in libs):
            fns = [_external(f.name(), lib) for (f, _), lib in zip(functions, libs)]
            if all(fn is not None for fn in fns):
                best = (i, flags, fns, libs)
                break
        if not any(failed(lib) for lib in libs):
            missing.insert(0, (i, flags, libs))
    start_background([(f, flags, rev) for _, flags, _ in missing for f, rev in functions])
    return best, missing


def _job_path(lib: str) -> str:
    return lib[:-len(".so")] + ".casadi"


def _record_failure(lib: str, why: str) -> None:
    with open(lib + ".err", "w") as fh:
        fh.write(why)


def failed(lib: str) -> str | None:
    """The error of an earlier background compile (or load) of ``lib`` (logged once), else
    None.  The ``.err`` file beside it expires after :data:`RETRY_S` (then it is tried again);
    delete it to try at once."""
    err = lib + ".err"
    try:
        if time.time() - os.path.getmtime(err) > RETRY_S:
            os.remove(err)
            return None
        with open(err) as fh:
            why = fh.read().strip()[:300]
    except FileNotFoundError:
        return None
    if lib not in _FAILED_LOGGED:
        _FAILED_LOGGED.add(lib)
        log.warning("the background compile of %s failed (%s): it is not used; FFPLAN_JIT=1 "
                    "compiles in the foreground and raises the error", lib, why)
    return why


def under_way(lib: str) -> bool:
    """Whether a compile of ``lib`` is under way: its job file exists and a live compile process
    holds its lock (the kernel drops the lock when that process dies, however it dies)."""
    return _held(_job_path(lib))


def _held(job: str) -> bool:
    """Whether a live process holds a lock on the job file ``job`` (False when there is none)."""
    try:
        fd = os.open(job, os.O_RDONLY)
    except FileNotFoundError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def start_background(jobs) -> list[str]:
    """Compile ``jobs`` (``(f, flags, with_reverse)`` each) in one detached, niced process
    (this module's ``main``), in order; the libraries it will write.  Jobs whose library is on
    disk, under way (:func:`under_way`) or failed (:func:`failed`) are left out.  Each job's
    file (``f`` serialised) is locked (shared) from before it appears until the compile process
    ends, and removed when its compile ends; a failure leaves ``lib + ".err"``; the process's
    messages go to ``compile.log`` in the cache folder."""
    cc = _compiler_or_raise()
    _prune_pending()
    fds, todo, batch = [], [], None
    try:
        todo = _write_jobs(jobs, cc, fds)
        if not todo:
            return []
        batch = f"{todo[0]['job']}.{os.getpid()}.batch.json"
        with open(f"{batch}.tmp", "w") as fh:
            json.dump({"cc": cc, "jobs": todo}, fh)
        os.replace(f"{batch}.tmp", batch)
        with open(os.path.join(cache_dir(), "compile.log"), "ab") as logf:
            proc = subprocess.Popen([sys.executable, "-m", __name__, batch], stdin=subprocess.DEVNULL,
                                    stdout=logf, stderr=logf, start_new_session=True, pass_fds=fds)
    except OSError as exc:          # an unwritable cache folder, no process: the VM goes on
        log.warning("cannot start the background compiles in %s (%s): CasADi's VM evaluates the "
                    "derivatives", cache_dir(), exc)
        for path in [j["job"] for j in todo] + ([batch] if batch else []):
            if os.path.exists(path):
                os.remove(path)
        return []
    finally:
        for fd in fds:                   # the child holds the locks now (or nobody)
            os.close(fd)
    libs = [j["lib"] for j in todo]
    for lib in libs:
        _PENDING[lib] = proc
    log.info("compiling %d libraries in the background (process %d: %s); CasADi's VM or an "
             "earlier library evaluates them meanwhile", len(libs), proc.pid,
             ", ".join(os.path.basename(x) for x in libs))
    return libs


def _prune_pending() -> None:
    for lib in [lib for lib, proc in _PENDING.items() if proc.poll() is not None]:
        del _PENDING[lib]          # ended (and reaped by poll)


def _write_jobs(jobs, cc: str, fds: list) -> list[dict]:
    """The job files of the ``jobs`` still to compile, each locked (shared) before it appears
    under its name; their descriptors are appended to ``fds`` (see :func:`start_background`)."""
    todo = []
    for f, flags, rev in jobs:
        flags = DEFAULT_FLAGS if flags is None else tuple(flags)
        lib = library_of(f, cc, flags, rev)
        if os.path.exists(lib) or under_way(lib) or failed(lib):
            continue
        job = _job_path(lib)
        tmp = f"{job}.{os.getpid()}.tmp"
        with open(tmp, "w") as fh:
            fh.write(f.serialize())
        fd = os.open(tmp, os.O_RDONLY)
        fcntl.flock(fd, fcntl.LOCK_SH)
        fds.append(fd)
        os.replace(tmp, job)
        todo.append({"job": job, "lib": lib, "flags": list(flags), "with_reverse": bool(rev)})
    return todo


def jobs_under_way() -> int:
    """Background compiles under way (or queued) in this machine's cache folder
    (:func:`cache_dir`), by any process: job files whose lock a live process holds."""
    n = 0
    for entry in os.scandir(cache_dir()):
        if entry.name.endswith(".casadi") and _held(entry.path):
            n += 1
    return n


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


def stop_pending() -> None:
    """Stop the background compiles this process started (their process groups; the test
    suite's clean-up: a compile killed mid-way leaves no library, and its job is retried)."""
    for proc in set(_PENDING.values()):
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            proc.wait()
    _PENDING.clear()


def _run_job(job: str, lib: str, cc: str, flags, with_reverse: bool) -> None:
    """One background compile: one at a time per cache folder (a lock file beside ``lib``).
    A compiler killed by a signal, or an OSError (a full disk), leaves no ``.err``: transient."""
    if not os.path.exists(job):
        return                          # done by another process meanwhile
    with open(os.path.join(os.path.dirname(lib), "compile.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not os.path.exists(lib):
                with open(job) as fh:
                    f = ca.Function.deserialize(fh.read())
                with tempfile.TemporaryDirectory(prefix="ffplan-jit-") as tmp:
                    build_library(generate_source(f, tmp, with_reverse), lib, cc, flags)
        except JitError as exc:
            if getattr(exc, "returncode", 1) > 0:
                _record_failure(lib, str(exc))
            log.warning("%s", exc)
        except OSError as exc:
            log.warning("compiling %s: %s", lib, exc)
        except RuntimeError as exc:    # CasADi could not read the job or generate its source
            _record_failure(lib, f"{type(exc).__name__}: {exc}")
            log.warning("compiling %s: %s", lib, exc)
        finally:
            if os.path.exists(job):
                os.remove(job)


def main(argv: list[str] | None = None) -> None:
    """``python -m ffplan.planner.ocp.compiled BATCH.json``: the background compiles
    :func:`start_background` runs, in order (``{"cc", "jobs": [{"job", "lib", "flags",
    "with_reverse"}]}``; the batch file is removed first)."""
    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("batch")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s ffplan compile [%(process)d] %(message)s")
    with open(a.batch) as fh:
        spec = json.load(fh)
    os.remove(a.batch)
    os.nice(10)
    for j in spec["jobs"]:
        _run_job(j["job"], j["lib"], spec["cc"], tuple(j["flags"]), j["with_reverse"])


if __name__ == "__main__":
    main()
