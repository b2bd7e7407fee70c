"""One cache-folder rule (ffplan.planner.cache)."""
from __future__ import annotations

from pathlib import Path

from ffplan.planner.cache import cache_dir, cache_root


def test_cache_dir_rule(monkeypatch, tmp_path):
    monkeypatch.delenv("FFPLAN_CACHE_DIR", raising=False)
    monkeypatch.delenv("FFPLAN_JIT_DIR", raising=False)
    assert cache_root() == Path.home() / ".cache" / "ffplan"
    assert cache_dir("piw") == Path.home() / ".cache" / "ffplan" / "piw"
    monkeypatch.setenv("FFPLAN_CACHE_DIR", str(tmp_path))
    assert cache_dir("piw") == tmp_path / "piw" and cache_dir("jit") == tmp_path / "jit"
    monkeypatch.setenv("FFPLAN_JIT_DIR", str(tmp_path / "mine"))
    assert cache_dir("jit") == tmp_path / "mine" and cache_dir("piw") == tmp_path / "piw"
    assert not (tmp_path / "piw").exists()                     # the rule does not create folders
