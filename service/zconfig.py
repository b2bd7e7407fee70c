"""Zenoh configurations of the planning node (:func:`build_config`) and of a client
(:func:`client_config`), and the config-file loader they share."""
from __future__ import annotations

import json
from pathlib import Path

import zenoh

from ffplan.planner.errors import InvalidRequestError

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"     # where a node listens unless told otherwise
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"    # where a client connects unless told otherwise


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


def listen_given(conf: zenoh.Config) -> bool:
    """Whether ``conf`` sets ``listen.endpoints`` itself: a list, or a per-mode map
    ``{router: [...], peer: [...], client: [...]}`` other than Zenoh's built-in default (which
    listens on every interface)."""
    value = json.loads(conf.get_json("listen/endpoints"))
    return value != json.loads(zenoh.Config().get_json("listen/endpoints"))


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


def build_config(*, listen: list[str] | None = None, connect: list[str] | None = None,
                 config_file: str | Path | None = None, scouting: bool = False,
                 mode: str | None = None) -> zenoh.Config:
    """A Zenoh config: a JSON5 file (optional) plus command-line overrides.

    Args:
        listen: endpoints to listen on (None: the file's ``listen.endpoints`` as written -- a
            list or a per-mode map -- if it sets them, else ``tcp/127.0.0.1:7447``).
        connect: endpoints to connect to (a router or other nodes).
        config_file: a full Zenoh JSON5 config (TLS, user/password, access control).
        scouting: enable multicast scouting.  Without it multicast scouting is
            switched off unless the config file switches it on explicitly.
        mode: ``"peer"`` (default), ``"client"`` or ``"router"``.
    """
    if config_file is not None:
        conf = config_from_file(config_file)
    else:
        conf = zenoh.Config()
    try:
        if mode is not None:
            conf.insert_json5("mode", json.dumps(mode))
        if listen is not None:
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        elif not listen_given(conf):
            # not set (Zenoh's per-mode default would listen on every interface): loopback only
            conf.insert_json5("listen/endpoints", json.dumps([DEFAULT_LISTEN]))
        set_connect_and_scouting(conf, connect, scouting)
    except zenoh.ZError as exc:
        raise InvalidRequestError(f"invalid zenoh option: {exc}", field="--listen/--connect",
                                  allowed="endpoints like tcp/127.0.0.1:7447") from None
    return conf


def client_config(*, connect: list[str] | str | None = None, config_file: str | Path | None = None,
                  mode: str = "peer", scouting: bool = False) -> zenoh.Config:
    """A Zenoh config for a client session.

    Without a config file: a peer that connects to ``connect`` (default
    ``tcp/127.0.0.1:7447``), listens nowhere and has multicast scouting off
    (unless ``scouting``).  With a file (credentials, TLS), the file's settings
    stay; ``connect`` is added when given; listen endpoints and multicast
    scouting the file does not set are off.
    """
    if isinstance(connect, str):
        connect = [connect]
    if config_file is not None:
        conf = config_from_file(config_file)
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("listen/endpoints", "[]")
        if not connect:
            connect = [DEFAULT_CONNECT]
    try:
        if not listen_given(conf):
            conf.insert_json5("listen/endpoints", "[]")     # a client listens nowhere unless the file says so
        set_connect_and_scouting(conf, connect, scouting)
    except zenoh.ZError as exc:
        raise InvalidRequestError(f"invalid endpoint: {exc}", field="--connect", value=connect,
                                  allowed="e.g. tcp/127.0.0.1:7447") from None
    return conf
