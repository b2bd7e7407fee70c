"""Zenoh configuration files, shared by the planning node and the client."""
from __future__ import annotations

from pathlib import Path

import zenoh

from planner.errors import InvalidRequestError


def config_from_file(config_file: str | Path) -> zenoh.Config:
    """Load a full Zenoh JSON5 config (TLS, user/password, access control).

    Raises :class:`InvalidRequestError` naming ``--config`` when the file is
    missing or Zenoh rejects it.
    """
    p = Path(config_file)
    if not p.is_file():
        raise InvalidRequestError(f"zenoh config file not found: {p}", field="--config", value=str(p))
    try:
        return zenoh.Config.from_file(str(p))
    except zenoh.ZError as exc:
        raise InvalidRequestError(f"invalid zenoh config {p}: {exc}", field="--config",
                                  value=str(p), allowed="a Zenoh JSON5 config") from None
