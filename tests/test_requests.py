"""ffplan.service.requests: the answer of a service request and the state of one in flight."""
from __future__ import annotations

from concurrent.futures import Future

import numpy as np

from ffplan.planner.results.plan import Plan
from ffplan.service.requests import PendingRequest, ServiceReply


def test_service_reply_to_plan():
    n = 3
    z = np.zeros((n, 2))
    plan = Plan(problem="p", status="solved", robot={"urdf": "x.urdf", "root": "planar", "ee_frame": "ee"},
                mode="free-floating", goal={"ee_position": [1.0, 0.0]}, joint_names=["a", "b"],
                t=np.linspace(0, 1, n), q=z, qd=z, base=np.zeros((n, 3)), ee=z).to_dict()
    r = ServiceReply(plan=plan, node="n-1", request_id="r")
    assert r.status == "solved" and r.attempts == [] and r.server == {}
    assert r.to_plan().problem == "p"


def test_pending_request_defaults():
    req = PendingRequest(rid="r", payload=b"{}", timeout_s=None, future=Future(), t0=0.0, discover_until=1.0)
    assert req.answered and req.attempt == 0 and req.excluded == set() and req.guard == float("inf")
    assert req.attempts == [] and req.last_error is None
