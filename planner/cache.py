"""Where ffplan keeps its on-disk caches: one rule for every kind of cache.

A cache of kind ``kind`` lives in ``$FFPLAN_CACHE_DIR/<kind>``, by default
``~/.cache/ffplan/<kind>``.  A kind may have its own override variable
(:data:`OVERRIDES`; the compiled-function cache honours ``FFPLAN_JIT_DIR``).
Kinds in use: ``"piw"`` (the PIW analyses, :mod:`ffplan.planner.analysis.piw_cache`)
and ``"jit"`` (compiled interval functions, :mod:`ffplan.planner.ocp.compiled`).

The folder is not created here: a cache that cannot write skips writing.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["CACHE_ENV", "OVERRIDES", "cache_root", "cache_dir"]

CACHE_ENV = "FFPLAN_CACHE_DIR"
OVERRIDES = {"jit": "FFPLAN_JIT_DIR"}     # kind -> environment variable naming its own folder


def cache_root() -> Path:
    """The folder of all caches: ``$FFPLAN_CACHE_DIR``, default ``~/.cache/ffplan``."""
    root = os.environ.get(CACHE_ENV) or str(Path.home() / ".cache" / "ffplan")
    return Path(root).expanduser()


def cache_dir(kind: str) -> Path:
    """The folder of the caches of ``kind`` (evaluated at each call, so the environment may change).

    ``OVERRIDES[kind]`` when that variable is set, else ``cache_root() / kind``.
    """
    override = OVERRIDES.get(kind)
    if override and os.environ.get(override):
        return Path(os.environ[override]).expanduser()
    return cache_root() / kind
