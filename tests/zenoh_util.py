"""Shared helpers for tests that open real Zenoh sessions (loopback only).

* :func:`free_port` -- a TCP port on 127.0.0.1 that was free a moment ago;
* :func:`node_config` / :func:`client_config` -- Zenoh configs bound to
  127.0.0.1 with multicast scouting off (nothing leaves the machine);
* :class:`ServeProcess` -- an ``ffplan serve`` child process (own process
  group, so its workers die with it), waited for by its ready line and always
  terminated (SIGTERM, then SIGKILL of the group);
* :func:`wait_until` -- poll a predicate with a deadline (no sleeps as
  synchronisation).
"""
from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

TESTS_DIR = Path(__file__).resolve().parent
REPO = TESTS_DIR.parent
FAKE_TARGET = "svc_fake_solver:fake_plan"
READY_TIMEOUT_S = 90.0      # [s] an `ffplan serve` child must print its ready line by then


def free_port() -> int:
    """A TCP port on 127.0.0.1 the OS just reported free."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def node_config(port: int, connect: list[str] | None = None, auth: dict | None = None) -> zenoh.Config:
    """A peer listening on 127.0.0.1:``port``, multicast scouting off."""
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", json.dumps([endpoint(port)]))
    c.insert_json5("connect/endpoints", json.dumps(connect or []))
    c.insert_json5("scouting/multicast/enabled", "false")
    if auth:
        c.insert_json5("transport/auth/usrpwd", json.dumps(auth))
    return c


def client_config(ports: list[int], auth: dict | None = None) -> zenoh.Config:
    """A peer that listens nowhere and connects to 127.0.0.1 ``ports``, multicast scouting off."""
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", "[]")
    c.insert_json5("connect/endpoints", json.dumps([endpoint(p) for p in ports]))
    c.insert_json5("scouting/multicast/enabled", "false")
    if auth:
        c.insert_json5("transport/auth/usrpwd", json.dumps(auth))
    return c


def wait_until(pred, timeout_s: float, interval_s: float = 0.02, what: str = "condition"):
    """Poll ``pred()`` until truthy; returns its value or raises AssertionError at the deadline."""
    end = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() >= end:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        ev = threading.Event()
        ev.wait(interval_s)        # a bounded poll interval, not synchronisation


def child_env() -> dict:
    """Environment for child processes: the tests dir importable (fake solver), quiet logs."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS_DIR), str(REPO)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env.setdefault("RUST_LOG", "error")
    env["PYTHONUNBUFFERED"] = "1"
    return env


class ServeProcess:
    """``python -m ffplan serve ...`` as a child process in its own process group.

    Args:
        port: listen port on 127.0.0.1.
        args: extra ``ffplan serve`` arguments.
        node_id: ``--node-id``.
        listen: the ``--listen`` endpoint (default ``tcp/127.0.0.1:<port>``; False: no ``--listen``).
    """

    def __init__(self, port: int, *args: str, node_id: str | None = None, verbose: bool = False,
                 listen: str | bool | None = None):
        self.port = port
        self.node_id = node_id
        flag = [] if listen is False else ["--listen", listen or endpoint(port)]
        cmd = [sys.executable, "-m", "ffplan"] + (["-v"] if verbose else []) + ["serve"] + flag + list(args)
        if node_id:
            cmd += ["--node-id", node_id]
        self.cmd = cmd
        self.proc = subprocess.Popen(cmd, cwd=str(REPO), env=child_env(), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.lines: queue.Queue = queue.Queue()
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._readers = [threading.Thread(target=self._read, args=(self.proc.stdout, self.stdout, True), daemon=True),
                         threading.Thread(target=self._read, args=(self.proc.stderr, self.stderr, False), daemon=True)]
        for t in self._readers:
            t.start()

    def _read(self, stream, sink: list, to_queue: bool) -> None:
        for line in stream:
            sink.append(line)
            if to_queue:
                self.lines.put(line)
        if to_queue:
            self.lines.put(None)

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> str:
        """Block until the ready line; returns the node id it names."""
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"ffplan serve not ready in {timeout_s:g} s; stderr:\n{''.join(self.stderr)}")
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            if line is None:
                raise AssertionError(f"ffplan serve exited ({self.proc.poll()}); stderr:\n{''.join(self.stderr)}")
            if " ready;" in line:
                nid = line.split("node ", 1)[1].split(" ready;", 1)[0]
                self.node_id = nid
                return nid

    @property
    def pid(self) -> int:
        return self.proc.pid

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, sig)

    def kill_group(self) -> None:
        """SIGKILL the server and every process of its group (its workers)."""
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(10)

    def stop(self, timeout_s: float = 20.0) -> int | None:
        """SIGTERM and wait; SIGKILL the group if it does not exit in time. Returns the exit code."""
        if self.proc.poll() is None:
            self.signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                pass
        rc = self.proc.poll()
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)     # leftovers (workers) of the group
        except (ProcessLookupError, PermissionError):
            pass
        if rc is None:
            self.proc.wait(10)
        for t in self._readers:
            t.join(5)
        return rc


def rss_tree_kb(pid: int) -> int:
    """Resident memory [kB] of ``pid`` and all its descendants (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(ppid, []).append(int(d.name))
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            pass
        todo.extend(children.get(p, []))
    return total


# --------------------------------------------------------------------------------------------
# malformed requests (shared by test_protocol and test_server)
# --------------------------------------------------------------------------------------------
def malformed_requests(rng, n: int, *, max_bytes: int, timeout_max: float, valid_problem: str = "planar3-reach"):
    """``n`` malformed plan-request payloads with the error code each must get.

    Returns ``[(label, payload_bytes | None, expected_code), ...]``, cycling
    over the categories below with seeded random variations (``rng`` is a
    ``numpy.random.Generator``).  All are rejected by the protocol layer,
    before any solve.
    """
    ok = valid_problem

    def j(d) -> bytes:
        return json.dumps(d).encode()

    def rand_word(k=8) -> str:
        return "".join(chr(int(c)) for c in rng.integers(97, 123, size=k))

    makers = [
        ("not JSON", lambda: rand_word(int(rng.integers(1, 30))).encode(), "INVALID_REQUEST"),
        ("truncated JSON", lambda: j({"problem": ok, "timeout_s": 5})[: int(rng.integers(1, 20))], "INVALID_REQUEST"),
        ("binary garbage", lambda: bytes(rng.integers(128, 256, size=int(rng.integers(4, 64))).astype("uint8")),
         "INVALID_REQUEST"),
        ("empty payload", lambda: b"", "INVALID_REQUEST"),
        ("no payload", lambda: None, "INVALID_REQUEST"),
        ("top level not an object", lambda: j([[], 1, "x", None, True, 2.5][int(rng.integers(0, 6))]), "INVALID_REQUEST"),
        ("NaN", lambda: b'{"problem": "%s", "timeout_s": NaN}' % ok.encode(), "INVALID_REQUEST"),
        ("Infinity", lambda: b'{"problem": "%s", "overrides": {"horizon": {"duration": Infinity}}}' % ok.encode(),
         "INVALID_REQUEST"),
        ("-Infinity", lambda: b'{"problem": "%s", "overrides": {"goal": {"ee_position": [-Infinity, 0]}}}' % ok.encode(),
         "INVALID_REQUEST"),
        ("overflowing number", lambda: b'{"problem": "%s", "timeout_s": 1e%d}' % (ok.encode(), int(rng.integers(309, 999))),
         "INVALID_REQUEST"),
        ("huge integer", lambda: b'{"problem": "%s", "seed": %s}' % (ok.encode(), b"9" * 5000), "INVALID_REQUEST"),
        ("problem not a string/object", lambda: j({"problem": [1, None, 3.5, True, ["a"]][int(rng.integers(0, 5))]}),
         "INVALID_REQUEST"),
        ("missing problem", lambda: j({"overrides": {}, "timeout_s": 3}), "INVALID_REQUEST"),
        ("overrides not an object", lambda: j({"problem": ok, "overrides": [[1], "x", 3, True][int(rng.integers(0, 4))]}),
         "INVALID_REQUEST"),
        ("timeout_s wrong type", lambda: j({"problem": ok, "timeout_s": ["5", True, [1], {"s": 1}][int(rng.integers(0, 4))]}),
         "INVALID_REQUEST"),
        ("timeout_s not positive", lambda: j({"problem": ok, "timeout_s": float(-rng.uniform(0, 100)) if rng.random() < 0.8 else 0}),
         "INVALID_REQUEST"),
        ("timeout_s above max", lambda: j({"problem": ok, "timeout_s": timeout_max * (1.0 + float(rng.uniform(0.01, 10)))}),
         "INVALID_REQUEST"),
        ("seed wrong", lambda: j({"problem": ok, "seed": ["1", 1.5, -3, True, 2**40][int(rng.integers(0, 5))]}),
         "INVALID_REQUEST"),
        ("warm_start wrong", lambda: j({"problem": ok, "warm_start": ["yes", 1, None, [True]][int(rng.integers(0, 4))]}),
         "INVALID_REQUEST"),
        ("id wrong", lambda: j({"problem": ok, "id": [5, "", "has space", "x" * 200, "semi;colon"][int(rng.integers(0, 5))]}),
         "INVALID_REQUEST"),
        ("unknown key", lambda: j({"problem": ok, rand_word(): 1}), "INVALID_REQUEST"),
        ("unknown problem", lambda: j({"problem": "no-such-" + rand_word(6)}), "UNKNOWN_PROBLEM"),
        ("path as problem", lambda: j({"problem": ["/etc/passwd", "../problems/planar3-reach.toml", "x.toml",
                                                  "a/b", "~root"][int(rng.integers(0, 5))]}), "INVALID_REQUEST"),
        ("robot file in overrides", lambda: j({"problem": ok, "overrides": {"robot": {
            "urdf": "/etc/passwd", "root": "planar", "ee_frame": "ee"}}}), "INVALID_REQUEST"),
        ("robot path in inline problem", lambda: j({"problem": {"robot": "../../etc/x", "start": {"q": [0]}}}),
         "INVALID_REQUEST"),
        ("duplicate key", lambda: b'{"problem": "%s", "problem": "%s"}' % (ok.encode(), ok.encode()), "INVALID_REQUEST"),
        ("oversized payload", lambda: j({"problem": ok, "overrides": {"pad": "x" * (max_bytes + int(rng.integers(1, 5000)))}}),
         "INVALID_REQUEST"),
        ("hostile nesting", lambda: b'{"problem": "%s", "overrides": %s%s}' % (
            ok.encode(), b'{"a":' * int(rng.integers(40, 20000)), b"1" + b"}" * 3), "INVALID_REQUEST"),
        ("hostile array nesting", lambda: b"[" * int(rng.integers(40, max_bytes // 2)), "INVALID_REQUEST"),
        ("control character", lambda: b'{"problem": "planar3\x01reach"}', "INVALID_REQUEST"),
    ]
    out = []
    for i in range(n):
        label, make, code = makers[i % len(makers)]
        out.append((label, make(), code))
    return out


@contextlib.contextmanager
def serve_pair(first: tuple, second: tuple):
    """Two ``ffplan serve`` children, the second joining the network through the first:
    ``first`` / ``second`` are ``(node_id, *serve args)``; yields both, stops both."""
    a = ServeProcess(free_port(), *first[1:], node_id=first[0])
    b = None
    try:
        a.wait_ready()
        b = ServeProcess(free_port(), *second[1:], "--connect", endpoint(a.port), node_id=second[0])
        b.wait_ready()
        yield a, b
    finally:
        for s in (b, a):
            if s is not None:
                s.stop()
