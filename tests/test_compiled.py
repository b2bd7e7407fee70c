"""ffplan.planner.ocp.compiled: opt-in C compilation of the interval functions, cached on disk
by source hash; the compiled functions give the VM's numbers; no silent fallback."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ffplan.planner.ocp.blocks import get_blocks
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.ocp import compiled, gauss, solve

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
