"""ffplan.service.responder: one answer per query, then the query is dropped (a stand-in query object)."""
from __future__ import annotations

import json

from ffplan.planner.errors import BusyError
from ffplan.service import protocol as P
from ffplan.service.responder import Responder


class FakeQuery:
    def __init__(self):
        self.replies, self.errors, self.dropped = [], [], 0

    def reply(self, key, payload, encoding=None, attachment=None):
        self.replies.append((key, payload, attachment))

    def reply_err(self, payload, encoding=None):
        self.errors.append(payload)

    def drop(self):
        self.dropped += 1


def test_a_plan_is_sent_once_with_its_attachment():
    q, seen = FakeQuery(), []
    r = Responder(q, "ffplan/nodes/n/plan", seen.append)
    r.request_id = "r-1"
    r.ok(b'{"schema": "ffplan/plan@1"}', "solved", {"node": "n", "queued_s": 0.1})
    r.ok(b"again", "solved")                     # a second answer is dropped
    r.err(BusyError("late"))
    assert len(q.replies) == 1 and not q.errors and q.dropped == 1
    key, payload, att = q.replies[0]
    info = json.loads(att)
    assert key == "ffplan/nodes/n/plan" and info["id"] == "r-1" and info["node"] == "n" and info["node_s"] >= 0
    assert seen == [None]


def test_an_error_is_sent_once_and_counted_by_code():
    q, seen = FakeQuery(), []
    r = Responder(q, "ffplan/plan", seen.append)
    r.err({"code": "TIMEOUT", "message": "too slow", "field": "timeout_s", "traceback": "x"})
    r.ok(b"{}")
    assert len(q.errors) == 1 and not q.replies and q.dropped == 1
    assert P.parse_error_payload(q.errors[0]) == {"code": "TIMEOUT", "message": "too slow", "field": "timeout_s"}
    assert seen == ["TIMEOUT"]
    q2, seen2 = FakeQuery(), []
    Responder(q2, "k", seen2.append).ok(b"{}", "failed")
    assert seen2 == ["FAILED_PLAN"]
