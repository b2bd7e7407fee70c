"""ffplan.service.zconfig: the Zenoh configs of a node and of a client (no session is opened)."""
from __future__ import annotations

import json

import pytest

from ffplan.planner.errors import InvalidRequestError
from ffplan.service.zconfig import build_config
from ffplan.service.zconfig import client_config as cc


def test_build_config_defaults_and_scouting(tmp_path):
    c = build_config()
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(build_config(scouting=True).get_json("scouting/multicast/enabled")) is True
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:0"] }, scouting: { multicast: { enabled: true } } }')
    c = build_config(config_file=f)
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]       # the file's, not the default
    assert json.loads(c.get_json("scouting/multicast/enabled")) is True             # the file decides
    c = build_config(config_file=f, connect=["tcp/127.0.0.1:9"])
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]
    bare = tmp_path / "bare.json5"
    bare.write_text('{ mode: "peer" }')          # no listen endpoints: loopback default, not every interface
    assert json.loads(build_config(config_file=bare).get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(cc(config_file=bare).get_json("listen/endpoints")) == []
    assert json.loads(cc(config_file=bare).get_json("scouting/multicast/enabled")) is False
    assert json.loads(cc(connect="tcp/127.0.0.1:9").get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]
    with pytest.raises(InvalidRequestError):
        build_config(config_file=tmp_path / "missing.json5")


def test_a_per_mode_listen_map_is_kept_as_written(tmp_path):
    f = tmp_path / "map.json5"
    f.write_text('{ mode: "peer", listen: { endpoints: { peer: ["tcp/127.0.0.1:7999"], router: ["tcp/127.0.0.1:7998"] } } }')
    want = {"peer": ["tcp/127.0.0.1:7999"], "router": ["tcp/127.0.0.1:7998"]}
    assert json.loads(build_config(config_file=f).get_json("listen/endpoints")) == want
    assert json.loads(cc(config_file=f).get_json("listen/endpoints")) == want
    # --listen still wins over the file
    assert json.loads(build_config(config_file=f, listen=["tcp/127.0.0.1:7000"]).get_json("listen/endpoints")) \
        == ["tcp/127.0.0.1:7000"]
