"""Checks of the files a command is asked to write (``-o``, ``--plot``), made before any work.

A missing folder is an error naming it rather than a tree created from the root: a typo in
``-o /nonexistent/dir/p.json`` should not leave ``/nonexistent`` behind.
"""
from __future__ import annotations

from pathlib import Path

from ffplan.planner.errors import InvalidRequestError

__all__ = ["check_output"]


def check_output(path: str | Path | None, flag: str) -> Path | None:
    """``path`` as a :class:`Path` once its folder exists and it is not itself a folder.

    Args:
        path: the file the command will write (None: nothing to check).
        flag: the option that gave it (``"-o"``, ``"--plot"``), named in the error.

    Raises:
        InvalidRequestError: the folder is missing or not a folder, or ``path`` is a folder.
    """
    if path is None:
        return None
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise InvalidRequestError(f"{flag}: folder {parent} does not exist (create it first)",
                                  field=flag, value=str(path), allowed="a file in an existing folder")
    if not parent.is_dir():
        raise InvalidRequestError(f"{flag}: {parent} is not a folder", field=flag, value=str(path),
                                  allowed="a file in an existing folder")
    if p.is_dir():
        raise InvalidRequestError(f"{flag}: {p} is a folder, not a file", field=flag, value=str(path),
                                  allowed="a file path")
    return p
