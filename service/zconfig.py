"""Zenoh configuration files, shared by the planning node and the client."""
from __future__ import annotations

import json
from pathlib import Path

import zenoh

from ffplan.planner.errors import InvalidRequestError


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


def set_connect_and_scouting(conf: zenoh.Config, connect, scouting: bool) -> None:
    """Add ``connect`` endpoints (if any) and set multicast scouting: on when asked, off when
    neither the caller nor the config file switched it on.  Raises ``zenoh.ZError`` on a bad
    endpoint (callers name their own field)."""
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if scouting:
        conf.insert_json5("scouting/multicast/enabled", "true")
    elif json.loads(conf.get_json("scouting/multicast/enabled")) is None:
        conf.insert_json5("scouting/multicast/enabled", "false")
