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

The default is ``FFPLAN_JIT=auto`` (also when the variable is unset): compile when a C
compiler is on the PATH, else CasADi's VM evaluates the derivatives (logged once per
process).  ``FFPLAN_JIT=1`` (or :func:`set_mode`) asks for compilation: when no compiler is
found or it fails, :func:`compile_function` raises :class:`JitError`; ``FFPLAN_JIT=0`` turns
it off.  The path used (``"vm"`` or the library's path) is reported by the transcription
(``Transcription.info["derivatives"]``) and in ``plan.extra``.  A compile happens when an NLP
is built: the plan pipeline's set-up, outside a request's budget.
"""
from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import time

import casadi as ca

from ffplan.planner.cache import cache_dir as cache_folder
from ffplan.planner.errors import SolverFailedError

__all__ = ["JitError", "set_mode", "enabled", "cache_dir", "compiler", "compile_function",
           "generate_source", "library_path", "build_library", "DEFAULT_FLAGS", "DEFAULT_MODE"]

log = logging.getLogger(__name__)

DEFAULT_FLAGS = ("-O0", "-fPIC", "-shared")   # -O0: see the module docstring
DEFAULT_MODE = "auto"            # FFPLAN_JIT when the variable is unset
_MODE = {"jit": None}            # None: from the environment
_LOGGED = {"vm": False, "cc": False}   # the auto mode's choice is logged once per process


class JitError(SolverFailedError):
    """Compilation of an interval function was asked for and failed (no compiler, error)."""


def set_mode(jit: bool | None) -> None:
    """Force compilation on/off (``None``: follow ``FFPLAN_JIT``)."""
    _MODE["jit"] = jit


def enabled() -> bool:
    """Whether interval functions are compiled: :func:`set_mode`, else ``FFPLAN_JIT``
    (default :data:`DEFAULT_MODE`): ``1`` / ``true`` / ``yes`` / ``on`` (a missing compiler
    is then an error), ``auto`` (compile when a C compiler is on the PATH; the choice is
    logged once), anything else off."""
    if _MODE["jit"] is not None:
        return bool(_MODE["jit"])
    v = os.environ.get("FFPLAN_JIT", DEFAULT_MODE).strip().lower()
    if v == "auto":
        cc = compiler()
        if cc is None and not _LOGGED["vm"]:
            _LOGGED["vm"] = True
            log.warning("FFPLAN_JIT=auto: no C compiler (CC, cc, gcc, clang) on the PATH; "
                        "CasADi's VM evaluates the derivatives (slower solves)")
        elif cc is not None and not _LOGGED["cc"]:
            _LOGGED["cc"] = True
            log.info("FFPLAN_JIT=auto: compiling the interval derivatives with %s", cc)
        return cc is not None
    return v in ("1", "true", "yes", "on")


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
    """The cached library of a C source: named by a hash of the source, compiler and flags."""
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


def compile_function(f: ca.Function, flags=DEFAULT_FLAGS,
                     with_reverse: bool = False) -> tuple[ca.Function, dict]:
    """``f`` as a compiled external function, and ``{"path", "compiled_now", "compile_s"}``.

    ``with_reverse``: the library also holds ``f.reverse(1)`` (CasADi's ``adj1_<name>``),
    which the external function then uses for reverse-mode derivatives (one adjoint
    direction; nothing else is differentiable).

    Raises:
        JitError: no C compiler, or the compiler failed.
    """
    cc = compiler()
    if cc is None:
        raise JitError("FFPLAN_JIT asks for compiled interval functions but no C compiler "
                       "(CC, cc, gcc, clang) is on the PATH", field="FFPLAN_JIT", value="1",
                       allowed="a C compiler on the PATH, or FFPLAN_JIT=0")
    name = f.name()
    with tempfile.TemporaryDirectory(prefix="ffplan-jit-") as tmp:
        src = generate_source(f, tmp, with_reverse)
        with open(src, "rb") as fh:
            lib = library_path(name, fh.read(), cc, flags)
        t0 = time.perf_counter()
        compiled_now = not os.path.exists(lib)
        if compiled_now:
            build_library(src, lib, cc, flags)
        dt = time.perf_counter() - t0
    ext = ca.external(name, lib)
    log.info("%s: compiled library %s (%s, %.1f s)", name, lib,
             "compiled now" if compiled_now else "from the cache", dt)
    return ext, {"path": lib, "compiled_now": compiled_now, "compile_s": dt}
