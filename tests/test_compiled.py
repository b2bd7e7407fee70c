"""ffplan.planner.ocp.compiled: C compilation of the interval functions (now, or in the
background by default), cached on disk by a hash of the function; the compiled functions give
the VM's numbers; no silent fallback."""
from __future__ import annotations

import fcntl
import os
import shutil
import time

import casadi as ca
import numpy as np
import pytest

from ffplan.planner.ocp.blocks import get_blocks
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.ocp import compiled, gauss, solve
from ffplan.planner.planning.builds import BuildCache

TOL_COMPILED = 1e-12       # compiled C vs CasADi's VM, same instructions (relative)


@pytest.fixture
def jit_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("FFPLAN_JIT_DIR", str(tmp_path))
    yield tmp_path
    compiled.set_mode(None)


def test_mode_follows_the_environment(monkeypatch):
    compiled.set_mode(None)
    monkeypatch.setenv("FFPLAN_JIT", "0")
    assert not compiled.enabled()
    monkeypatch.setenv("FFPLAN_JIT", "1")
    assert compiled.enabled()
    compiled.set_mode(False)
    assert not compiled.enabled()
    compiled.set_mode(None)
    monkeypatch.setenv("FFPLAN_JIT", "auto")
    assert compiled.enabled() == (compiled.compiler() is not None)
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", "/nonexistent-ffplan")
    assert compiled.compiler() is None and not compiled.enabled()     # auto: off, no error


def test_default_is_auto_and_the_vm_fallback_is_logged_once(monkeypatch, caplog):
    compiled.set_mode(None)
    monkeypatch.delenv("FFPLAN_JIT", raising=False)
    assert compiled.DEFAULT_MODE == "auto"
    assert compiled.enabled() == (compiled.compiler() is not None)   # unset: compile when possible
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", "/nonexistent-ffplan")
    monkeypatch.setitem(compiled._LOGGED, "vm", False)
    with caplog.at_level("WARNING", logger=compiled.__name__):
        assert not compiled.enabled() and not compiled.enabled()
    vm = [r for r in caplog.records if "VM evaluates" in r.getMessage()]
    assert len(vm) == 1 and vm[0].levelname == "WARNING"


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on this machine")
def test_compiled_function_matches_and_is_cached(jit_dir):
    x = ca.SX.sym("x", 3)
    f = ca.Function("f_test", [x], [ca.vertcat(ca.sin(x[0]) * x[1], ca.exp(x[2]) / (1 + x[0] ** 2))])
    g, info = compiled.compile_function(f)
    assert info["compiled_now"] and info["path"].startswith(str(jit_dir))
    v = np.array([0.3, -1.2, 0.7])
    assert np.allclose(np.asarray(g(v)).ravel(), np.asarray(f(v)).ravel(), rtol=TOL_COMPILED, atol=0)
    g2, info2 = compiled.compile_function(f)
    assert not info2["compiled_now"] and info2["path"] == info["path"]
    # another expression, another library
    h = ca.Function("f_test", [x], [ca.vertcat(ca.cos(x[0]) * x[1], x[2])])
    _, info3 = compiled.compile_function(h)
    assert info3["path"] != info["path"]


def test_no_compiler_raises(jit_dir, monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(jit_dir))        # no compiler here
    x = ca.SX.sym("x")
    with pytest.raises(compiled.JitError) as ei:
        compiled.compile_function(ca.Function("f_nocc", [x], [x ** 2]))
    assert ei.value.code == "SOLVER_FAILED" and ei.value.field == "FFPLAN_JIT"


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on this machine")
def test_compiled_transcription_has_the_vm_derivatives(jit_dir):
    pr = load_problem("planar3-reach")
    ocp = build_ocp(pr, sigma=False)
    blocks = get_blocks(ocp.robot)
    compiled.set_mode(False)
    vm = gauss.transcribe(ocp.structure, blocks)
    compiled.set_mode(True)
    cc = gauss.transcribe(ocp.structure, blocks)
    assert vm.info["derivatives"]["eval"] == "vm"
    d = cc.info["derivatives"]
    assert d["eval"] == "compiled" and len(d["libraries"]) == 4   # interval, Hessian, Jacobian, gradient
    rng = np.random.default_rng(3)
    x = rng.normal(scale=0.3, size=vm.nx)
    lam = rng.normal(size=vm.ng)
    A = ca.DM(vm.hess_lag(x, ocp.p, 0.5, lam)).full()
    B = ca.DM(cc.hess_lag(x, ocp.p, 0.5, lam)).full()
    assert np.abs(A).max() > 0 and np.abs(A - B).max() <= TOL_COMPILED * np.abs(A).max()
    _, Ja = vm.jac_g(x, ocp.p)
    _, Jb = cc.jac_g(x, ocp.p)
    Ja, Jb = ca.DM(Ja).full(), ca.DM(Jb).full()
    assert np.abs(Ja - Jb).max() <= TOL_COMPILED * np.abs(Ja).max()
    _, ga = vm.grad_f(x, ocp.p)
    _, gb = cc.grad_f(x, ocp.p)
    ga, gb = np.asarray(ga).ravel(), np.asarray(gb).ravel()
    assert np.abs(ga).max() > 0 and np.abs(ga - gb).max() <= TOL_COMPILED * np.abs(ga).max()
    # and a solve with the compiled derivatives converges where the VM's does, to the same point
    lbx, ubx, lbg, ubg = vm.bounds(ocp)
    x0 = np.zeros(vm.nx)
    x0[vm.idx["q"]] = np.asarray(pr.start.q)
    x0[vm.idx["att"]] = ocp.att0
    res = []
    for tr in (vm, cc):
        S = solve.build(tr.x, tr.p, tr.f, tr.g, extra_options=tr.solver_options())
        res.append(solve.run(S, x0, ocp.p, lbx, ubx, lbg, ubg))
    assert res[0].converged and res[1].converged
    assert res[0].iterations == res[1].iterations
    assert np.abs(res[0].x - res[1].x).max() < 1e-8


def test_cache_dir_follows_the_project_cache(tmp_path, monkeypatch):
    monkeypatch.delenv("FFPLAN_JIT_DIR", raising=False)
    monkeypatch.setenv("FFPLAN_CACHE_DIR", str(tmp_path / "c"))
    assert compiled.cache_dir() == str(tmp_path / "c" / "jit")
    monkeypatch.setenv("FFPLAN_JIT_DIR", str(tmp_path / "j"))
    assert compiled.cache_dir() == str(tmp_path / "j")


@pytest.fixture
def auto_mode(jit_dir, monkeypatch):
    """The default mode (``auto``: background compiles), in an empty library folder."""
    compiled.set_mode(None)
    monkeypatch.setenv("FFPLAN_JIT", "auto")
    yield jit_dir
    assert compiled.wait_pending(WAIT_S)


WAIT_S = 600.0     # [s] upper bound on a background compile in these tests (2 shared cores)


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on this machine")
def test_auto_mode_compiles_in_the_background_and_the_build_swaps_it_in(auto_mode):
    """A structure built in ``auto`` mode with no library on disk is evaluated by the VM while a
    detached process compiles its four libraries at each level; the next BuildCache.get
    after they are on disk rebuilds it with the best level, and the compiled derivatives
    give the VM's numbers."""
    assert compiled.mode() == "background"
    ocp = build_ocp(load_problem("planar3-reach"), sigma=False)
    cache = BuildCache()
    first, fresh = cache.get(ocp)
    d = first.transcription.info["derivatives"]
    assert fresh and d["eval"] == "vm" and len(d["compiling"]) == 4 * len(compiled.LEVELS)
    assert first.transcription.compile_parts is not None
    assert compiled.wait_pending(WAIT_S) and not compiled.pending()
    assert all(os.path.exists(lib) for lib in d["compiling"])
    assert not list(auto_mode.glob("*.casadi")) and not list(auto_mode.glob("*.json")), \
        "the job and batch files are removed when the compiles end"
    swapped, fresh2 = cache.get(ocp)
    d2 = swapped.transcription.info["derivatives"]
    assert not fresh2 and d2["eval"] == "compiled" and d2["flags"] == " ".join(compiled.DEFAULT_FLAGS)
    assert d2["libraries"] == d["compiling"][-4:] and "compiling" not in d2
    assert swapped.transcription.compile_parts is None and cache.count == 1
    assert cache.get(ocp)[0] is swapped
    _same_derivatives(ocp, first.transcription, swapped.transcription)


def _same_derivatives(ocp, vm, cc) -> None:
    rng = np.random.default_rng(5)
    x, lam = rng.normal(scale=0.3, size=vm.nx), rng.normal(size=vm.ng)
    A = ca.DM(vm.hess_lag(x, ocp.p, 0.5, lam)).full()
    B = ca.DM(cc.hess_lag(x, ocp.p, 0.5, lam)).full()
    assert np.abs(A).max() > 0 and np.abs(A - B).max() <= TOL_COMPILED * np.abs(A).max()
    ga, gb = (np.asarray(t.grad_f(x, ocp.p)[1]).ravel() for t in (vm, cc))
    assert np.abs(ga - gb).max() <= TOL_COMPILED * np.abs(ga).max()


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on this machine")
def test_a_lower_level_on_disk_is_used_while_the_better_one_compiles(auto_mode, monkeypatch):
    """Only the -O0 libraries on disk: the transcription evaluates them, compiles the -O1 ones
    in the background and keeps its parts; once those are on disk it is rebuilt with them."""
    ocp = build_ocp(load_problem("planar3-reach"), sigma=False)
    blocks = get_blocks(ocp.robot)
    low, high = compiled.LEVELS[0], compiled.LEVELS[-1]
    monkeypatch.setattr(compiled, "LEVELS", (low,))
    gauss.transcribe(ocp.structure, blocks)              # starts the -O0 compiles only
    assert compiled.wait_pending(WAIT_S)
    monkeypatch.setattr(compiled, "LEVELS", (low, high))
    tr = gauss.transcribe(ocp.structure, blocks)
    d = tr.info["derivatives"]
    assert d["eval"] == "compiled" and d["flags"] == " ".join(low) and len(d["compiling"]) == 4
    assert compiled.LEVELS[tr.compile_parts.level] == low       # evaluates -O0, -O1 to come
    assert compiled.wait_pending(WAIT_S)
    up = gauss.with_compiled(tr)
    assert up.info["derivatives"]["flags"] == " ".join(high) and up.compile_parts is None
    assert gauss.with_compiled(up) is None
    _same_derivatives(ocp, tr, up)


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on this machine")
def test_a_failed_background_compile_is_recorded_logged_once_and_not_retried(auto_mode, monkeypatch,
                                                                               caplog):
    monkeypatch.setenv("CC", shutil.which("false"))     # a "compiler" that always fails
    x = ca.SX.sym("x", 2)
    f = ca.Function("f_fails", [x], [ca.sin(x) * x[0]])
    libs = compiled.start_background([(f, None, False)])
    assert len(libs) == 1 and compiled.failed(libs[0]) is None
    assert compiled.wait_pending(WAIT_S)
    assert os.path.exists(libs[0] + ".err") and not os.path.exists(libs[0])
    with caplog.at_level("WARNING", logger=compiled.__name__):
        assert compiled.start_background([(f, None, False)]) == []      # not tried again
        assert "failed" in compiled.failed(libs[0])
    warned = [r for r in caplog.records if "background compile" in r.getMessage()]
    assert len(warned) == 1 and libs[0] in warned[0].getMessage() and "exit 1" in compiled.failed(libs[0])
    assert not compiled.pending()
    old = time.time() - compiled.RETRY_S - 1               # an old failure is tried again
    os.utime(libs[0] + ".err", (old, old))
    assert compiled.failed(libs[0]) is None and not os.path.exists(libs[0] + ".err")


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on this machine")
def test_a_compile_under_way_elsewhere_is_not_started_twice(auto_mode):
    """A job file whose lock another process holds is a compile under way; once nobody holds
    it (that process died), the compile is started again."""
    x = ca.SX.sym("x")
    f = ca.Function("f_busy", [x], [x ** 3])
    lib = compiled.library_of(f, compiled.compiler())
    job = lib[:-3] + ".casadi"
    with open(job, "w") as fh:                 # "another process": a lock held on its job file
        fcntl.flock(fh, fcntl.LOCK_SH)
        assert compiled.under_way(lib) and compiled.start_background([(f, None, False)]) == []
        assert compiled.jobs_under_way() == 1 and lib not in compiled.pending()
    assert not compiled.under_way(lib) and compiled.jobs_under_way() == 0    # it died
    assert compiled.start_background([(f, None, False)]) == [lib]
    assert compiled.under_way(lib) or os.path.exists(lib)
    assert compiled.wait_pending(WAIT_S) and os.path.exists(lib) and not os.path.exists(job)
    assert not list(auto_mode.glob("*.json")) and not list(auto_mode.glob("*.tmp"))


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler on this machine")
def test_no_background_process_leaves_the_vm_and_a_warning(auto_mode, monkeypatch, caplog):
    def no_process(*a, **k):
        raise OSError("no processes left")
    monkeypatch.setattr(compiled.subprocess, "Popen", no_process)
    x = ca.SX.sym("x")
    f = ca.Function("f_noproc", [x], [x * 2])
    with caplog.at_level("WARNING", logger=compiled.__name__):
        assert compiled.start_background([(f, None, False)]) == []
    assert any("cannot start the background compiles" in r.getMessage() for r in caplog.records)
    assert not list(auto_mode.glob("*.casadi")) and not list(auto_mode.glob("*.json")), "jobs left"
    monkeypatch.undo()
    monkeypatch.setenv("FFPLAN_JIT_DIR", str(auto_mode))
    monkeypatch.setenv("FFPLAN_JIT", "auto")
    assert compiled.start_background([(f, None, False)]) == [compiled.library_of(f, compiled.compiler())]
