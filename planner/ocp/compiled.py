"""Optional C compilation of the per-interval derivative functions, cached on disk.

The NLP's cost is the evaluation of a few SX functions of *one* interval (the
Hessian block of the Lagrangian, the constraint Jacobian block; see
:mod:`ffplan.planner.ocp.gauss`), mapped over the intervals.  CasADi's SX
virtual machine evaluates them; generated C code compiled by the system's C
compiler evaluates the same instructions faster.  Compiling the whole NLP was
measured too slow per request (DESIGN §6: ~10 min); one interval function
compiles in seconds to tens of seconds, once per machine: the shared library is
kept under :func:`cache_dir` named by a hash of the generated C source, the
compiler and its flags, so a changed expression compiles anew and an unchanged
one is loaded.

What is compiled: the interval function (with its adjoint ``adj1_``, which
nlpsol's ``lam_p`` gradient uses) and the interval Hessian, Jacobian and
gradient blocks.  Measured (``tests/bench/bench_plan.py --hessian casadi
interval --jit off on``, one run, loaded 2-core machine, 6 / 20 seeded goals):
spatial7-reach median solve with the NLP built 437 ms (VM) -> 162 ms
(compiled), 24 iterations either way; the first cold build 0.67 -> 4.65 s
(``cc -O0`` on 2 MB of C for the Hessian block: 3.9 s in all; from the cache
later: ~0.4 s more than the VM for code generation and hashing); planar3-reach
9.5 -> 6.7 ms (compile 0.5 s).  ``-O1`` took 103 s for the same Hessian source
(gcc on one 89 k-statement function) for about 1.5x more speed: not used.

Opt-in: ``FFPLAN_JIT=1`` in the environment (or :func:`set_mode`);
``FFPLAN_JIT=auto`` compiles when a C compiler is on the PATH.  The mode
is never silently changed: when compilation is asked for and no compiler is
found or it fails, :func:`compile_function` raises :class:`JitError`; the path
used (``"vm"`` or the library's path) is logged and reported by the
transcription (``Transcription.info["derivatives"]``) and in ``plan.extra``.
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

from ffplan.planner.errors import SolverFailedError

log = logging.getLogger(__name__)

DEFAULT_FLAGS = ("-O0", "-fPIC", "-shared")   # -O1: 2 MB of C took 103 s (loaded), -O0 3 s
_MODE = {"jit": None}            # None: from the environment


class JitError(SolverFailedError):
    """Compilation of an interval function was asked for and failed (no compiler, error)."""


def set_mode(jit: bool | None) -> None:
    """Force compilation on/off (``None``: follow ``FFPLAN_JIT``)."""
    _MODE["jit"] = jit


def enabled() -> bool:
    """Whether interval functions are compiled: :func:`set_mode`, else ``FFPLAN_JIT``:
    ``1`` / ``true`` / ``yes`` / ``on`` (a missing compiler is then an error), ``auto``
    (compile when a C compiler is on the PATH; the choice is logged), anything else off."""
    if _MODE["jit"] is not None:
        return bool(_MODE["jit"])
    v = os.environ.get("FFPLAN_JIT", "0").strip().lower()
    if v == "auto":
        cc = compiler()
        log.info("FFPLAN_JIT=auto: %s", f"compiling with {cc}" if cc else
                 "no C compiler on the PATH, CasADi's VM evaluates the derivatives")
        return cc is not None
    return v in ("1", "true", "yes", "on")


def cache_dir() -> str:
    """Directory of compiled libraries: ``FFPLAN_JIT_DIR``, else ``$FFPLAN_CACHE_DIR/jit`` (the
    project's cache folder, as the PIW cache), else ``~/.cache/ffplan/jit``."""
    base = os.environ.get("FFPLAN_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache",
                                                              "ffplan")
    d = os.environ.get("FFPLAN_JIT_DIR") or os.path.join(base, "jit")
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
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(f)
        if with_reverse:
            cg.add(f.reverse(1))
        cg.generate(tmp + os.sep)
        src = os.path.join(tmp, f"{name}.c")
        with open(src, "rb") as fh:
            code = fh.read()
        key = hashlib.sha256(code + repr((os.path.basename(cc), tuple(flags),
                                          ca.__version__)).encode()).hexdigest()[:20]
        lib = os.path.join(cache_dir(), f"{name}-{key}.so")
        t0 = time.perf_counter()
        compiled_now = False
        if not os.path.exists(lib):
            out = f"{lib}.{os.getpid()}.tmp"       # same directory: an atomic rename
            log.info("compiling %s (%d kB of C) with %s %s", name, len(code) // 1024, cc,
                     " ".join(flags))
            r = subprocess.run([cc, *flags, src, "-o", out, "-lm"], capture_output=True, text=True)
            if r.returncode != 0:
                raise JitError(f"compiling {name} failed: {r.stderr.strip()[:300]}",
                               field="FFPLAN_JIT", value="1", allowed="FFPLAN_JIT=0")
            os.replace(out, lib)
            compiled_now = True
        dt = time.perf_counter() - t0
    ext = ca.external(name, lib)
    log.info("%s: compiled library %s (%s, %.1f s)", name, lib,
             "compiled now" if compiled_now else "from the cache", dt)
    return ext, {"path": lib, "compiled_now": compiled_now, "compile_s": dt}
