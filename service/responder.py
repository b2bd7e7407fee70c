"""Answering one plan query of a node exactly once.

Zenoh sends a query's final reply only when the query object is dropped, and a query answered
twice (a late worker result after a timeout, say) must not reach the client twice: a
:class:`Responder` wraps one query, replies (plan) or replies with an error, exactly once, then
drops the query.
"""
from __future__ import annotations

import json
import logging
import threading
import time
from typing import Callable

import zenoh

from ffplan.service import protocol

log = logging.getLogger(__name__)

JSON = zenoh.Encoding.APPLICATION_JSON


class Responder:
    """Answers one query exactly once (reply or reply_err), then drops it."""

    __slots__ = ("query", "key", "request_id", "_done", "_lock", "_on_answer", "t0")

    def __init__(self, query: zenoh.Query, key: str, on_answer: Callable[[str | None], None]):
        self.query = query
        self.key = key
        self.request_id: str | None = None
        self._done = False
        self._lock = threading.Lock()
        self._on_answer = on_answer
        self.t0 = time.monotonic()

    def _claim(self) -> bool:
        with self._lock:
            if self._done:
                log.error("query %s answered twice (second answer dropped)", self.key)
                return False
            self._done = True
            return True

    def ok(self, payload: bytes, status: str | None = None, info: dict | None = None) -> None:
        """Reply with a plan; the attachment is JSON ``{"id", "node", "queued_s", "worker_s", "node_s"}``."""
        if not self._claim():
            return
        self._on_answer(None if status != "failed" else "FAILED_PLAN")   # counted before the client can ask
        try:
            att = dict(info or {})
            att["id"] = self.request_id
            att["node_s"] = round(time.monotonic() - self.t0, 6)
            self.query.reply(self.key, payload, encoding=JSON, attachment=json.dumps(att).encode())
        except zenoh.ZError as exc:
            log.warning("could not send the reply to %s: %s", self.key, exc)
        finally:
            self._drop()

    def err(self, exc: BaseException | dict) -> None:
        if not self._claim():
            return
        obj = protocol.error_object(exc)
        self._on_answer(obj["code"])
        try:
            self.query.reply_err(protocol.error_payload(obj, self.request_id), encoding=JSON)
        except zenoh.ZError as e:
            log.warning("could not send the error reply to %s: %s", self.key, e)
        finally:
            self._drop()

    def _drop(self) -> None:
        try:
            self.query.drop()
        except zenoh.ZError:
            pass
        self.query = None
