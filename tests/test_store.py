"""ffplan.planner.batch.store: file names, the folder lock, stale temporaries."""
from __future__ import annotations

import pytest

from ffplan.planner.batch.store import (ERROR_SUFFIX, PLAN_SUFFIX, DirLock, error_path, plan_path,
                                        remove_stale_temporaries, unlink_if_there)
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.results.plan import write_text_atomic


def test_atomic_text_and_lock(tmp_path):
    write_text_atomic(tmp_path / "a.csv", "x,y\n")
    assert (tmp_path / "a.csv").read_text() == "x,y\n"
    assert not list(tmp_path.glob(".*.tmp"))
    (tmp_path / ".stale.json.abc.tmp").write_text("{")
    with DirLock(tmp_path):
        with pytest.raises(InvalidRequestError) as ei:
            with DirLock(tmp_path):
                pass
        assert ei.value.field == "out"
        assert remove_stale_temporaries(tmp_path) == 1
    with DirLock(tmp_path):                          # released
        pass




def test_paths_and_unlink(tmp_path):
    assert plan_path(tmp_path, "a-1").name == "a-1" + PLAN_SUFFIX
    assert error_path(tmp_path, "a-1").name == "a-1" + ERROR_SUFFIX
    p = tmp_path / "x"
    p.write_text("1")
    unlink_if_there(p)
    unlink_if_there(p)                                 # already gone: fine
    assert not p.exists()
