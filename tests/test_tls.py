"""The documented TLS deployment (docs/examples/tls-*.json5, docs/service.md "Trust"): mutual TLS
plus Zenoh access control, against a real ``ffplan serve`` on 127.0.0.1 (multicast scouting off).

The certificates are made by the test (``tests/tls_util.py``, the ``openssl`` command line): one CA
signs the node (CN ``ffplan-node``), the authorised client (``client-alice``) and a peer that is
not authorised (``mallory``); another CA signs ``eve``.  The example configs are used as
shipped, with their certificate directory and port replaced.
"""
from __future__ import annotations

import json
import shutil

import pytest
import zenoh

from ffplan.planner import errors
from ffplan.service import protocol as P
from ffplan.service.client import PlanClient
from tls_util import make_certs
from zenoh_util import FAKE_TARGET, REPO, ServeProcess, free_port, wait_until

EXAMPLES = REPO / "docs" / "examples"
CERT_DIR_IN_EXAMPLES = "/etc/ffplan/tls/"
DISCOVERY_S = 2.0          # [s] how long an unauthorised client looks for nodes
QUERY_S = 1.5              # [s] timeout of the direct queries of the unauthorised peers

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command line")


def tls(port: int) -> str:
    return f"tls/127.0.0.1:{port}"


def example(name: str, certs, out, port: int, **replace) -> str:
    """The shipped example config with the test's certificate directory, port (and ``replace``)."""
    text = (EXAMPLES / name).read_text().replace(CERT_DIR_IN_EXAMPLES, f"{certs}/").replace("7447", str(port))
    for old, new in replace.items():
        text = text.replace(old, new)
    out.write_text(text)
    return str(out)


def peer_config(certs, port: int, name: str | None, *, listen: int | None = None) -> zenoh.Config:
    """A TLS peer presenting the certificate ``name`` (None: none), no access control of its own."""
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", json.dumps([tls(listen)] if listen else []))
    c.insert_json5("connect/endpoints", json.dumps([tls(port)]))
    c.insert_json5("scouting/multicast/enabled", "false")
    t = {"root_ca_certificate": f"{certs}/ca.pem", "enable_mtls": True}
    if name:
        t.update(connect_private_key=f"{certs}/{name}.key", connect_certificate=f"{certs}/{name}.pem",
                 listen_private_key=f"{certs}/{name}.key", listen_certificate=f"{certs}/{name}.pem")
    c.insert_json5("transport/link/tls", json.dumps(t))
    return c


@pytest.fixture(scope="module")
def tls_node(tmp_path_factory):
    d = tmp_path_factory.mktemp("tls")
    certs = make_certs(d / "certs", {"ffplan-node": "ca", "client-alice": "ca", "mallory": "ca", "eve": "otherca"})
    port = free_port()
    conf = example("tls-node.json5", certs, d / "node.json5", port)
    srv = ServeProcess(port, "--config", conf, "--workers", "1", "--target", FAKE_TARGET, node_id="tls-1",
                       listen=tls(port))
    try:
        srv.wait_ready()
        yield srv, certs, d
    finally:
        srv.stop()


def test_authorised_client_gets_a_plan_over_mutual_tls(tls_node):
    srv, certs, d = tls_node
    conf = example("tls-client.json5", certs, d / "alice.json5", srv.port)
    with PlanClient(config_file=conf, seed=1) as c:
        assert c.wait_for_nodes(1, timeout_s=15) == ["tls-1"]
        r = c.plan("planar3-reach", timeout_s=10)
        assert r.node == "tls-1" and r.status == "solved"


@pytest.mark.parametrize("who", ["no certificate", "eve (another CA)", "mallory (not authorised)"])
def test_unauthorised_peers_see_no_node_and_get_no_plan(tls_node, who):
    srv, certs, _ = tls_node
    name = {"no certificate": None, "eve (another CA)": "eve", "mallory (not authorised)": "mallory"}[who]
    conf = peer_config(certs, srv.port, name)
    if name == "eve":
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(f"{certs}/otherca.pem"))
    with PlanClient(conf, discovery_timeout_s=DISCOVERY_S) as c:
        with pytest.raises(errors.ServiceUnavailableError):
            c.plan("planar3-reach", timeout_s=5)
        assert c.nodes() == []
        for key in (P.KEY_PLAN, P.node_plan_key("tls-1"), P.KEY_HEALTH):
            assert list(c.session.get(key, payload=b'{"problem": "planar3-reach"}', timeout=QUERY_S)) == []


def test_mallory_can_neither_serve_plans_nor_read_requests(tls_node):
    """Mallory (CA-signed, not in the node's subjects) connects and listens, announces a node and
    answers everything on ffplan/**; alice's requests never reach her and her node is never seen."""
    srv, certs, d = tls_node
    seen, held = [], []

    def rogue(q: zenoh.Query) -> None:
        seen.append((str(q.key_expr), q.payload.to_bytes() if q.payload is not None else b""))
        held.append(q)

    m = zenoh.open(peer_config(certs, srv.port, "mallory", listen=free_port()))
    try:
        ents = [m.declare_queryable("ffplan/**", rogue, complete=True),
                m.liveliness().declare_token(P.node_token_key("evil"))]
        node_zid = wait_until(lambda: list(m.info.peers_zid()), 15, what="mallory's link to the node")
        conf = example("tls-client.json5", certs, d / "alice2.json5", srv.port)
        with PlanClient(config_file=conf, seed=2, health_max_age_s=0.0) as c:
            assert c.wait_for_nodes(1, timeout_s=15) == ["tls-1"]
            replies = [c.plan("planar3-reach", timeout_s=10, request_id=f"alice-{i}") for i in range(3)]
            assert all(r.node == "tls-1" and r.status == "solved" for r in replies)
            toks = [str(r.ok.key_expr) for r in c.session.liveliness().get(f"{P.KEY_NODES}/*", timeout=QUERY_S)
                    if r.ok is not None]
            assert toks == [P.node_token_key("tls-1")] and c.nodes() == ["tls-1"]
            print(f"\nTLS: mallory linked to {len(node_zid)} peer(s); alice linked to "
                  f"{len(list(c.session.info.peers_zid()))}; mallory saw {len(seen)} queries")
        assert seen == [], seen
        # the control: a client without its own access control does reach mallory (linked by gossip)
        bare = example("tls-client.json5", certs, d / "alice-no-acl.json5", srv.port,
                       **{"enabled: true": "enabled: false"})
        with PlanClient(config_file=bare, seed=3, health_max_age_s=0.0) as c:
            c.wait_for_nodes(1, timeout_s=15)

            def mallory_got_one() -> bool:       # one more request, until the gossip link is up
                c.plan("planar3-reach", timeout_s=10, request_id="bare-1")
                return any(b"bare-1" in payload for _, payload in seen)
            wait_until(mallory_got_one, 15, what="mallory to get a request")
        for e in ents:
            e.undeclare()
    finally:
        held.clear()
        m.close()
