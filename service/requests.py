"""A plan request of the client while in flight, and the answer it resolves to."""
from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass, field

from ffplan.planner.errors import FFPlanError
from ffplan.planner.results.plan import Plan


@dataclass
class ServiceReply:
    """A plan answered by the service.

    Attributes:
        plan: the plan JSON (dict, schema ``ffplan/plan@1``).
        node: id of the node that answered.
        request_id: the request id (sent with every attempt).
        attempts: ``[{"node", "outcome"}]`` in order (outcome: ``"plan"``,
            ``"BUSY"``, ``"node lost"``, ``"no reply"``, ``"timeout"`` (Zenoh's query timeout),
            ``"stalled"`` (the node's health probe timed out), ``"VERIFICATION_FAILED"``, an error code).
        elapsed_s: wall time from submit to answer [s].
        server: the node's timing ``{"queued_s", "worker_s", "node_s"}`` [s] (reply attachment).
    """

    plan: dict
    node: str
    request_id: str
    attempts: list = field(default_factory=list)
    elapsed_s: float = 0.0
    server: dict = field(default_factory=dict)

    @property
    def status(self) -> str:
        return str(self.plan.get("status"))

    def to_plan(self) -> Plan:
        return Plan.from_dict(self.plan)


@dataclass
class PendingRequest:
    """One request of :class:`ffplan.service.client.PlanClient` until it is resolved: its payload, its
    future, the node asked now (``attempt``), the nodes tried (``attempts``, ``excluded``) and
    its deadlines (``discover_until``: wait for a first node until then; ``guard``: give up then)
    [``time.monotonic()`` s]."""

    rid: str
    payload: bytes
    timeout_s: float | None
    future: Future
    t0: float
    discover_until: float
    pinned: str | None = None
    node: str | None = None
    attempt: int = 0
    answered: bool = True          # the current attempt is closed (nothing outstanding)
    excluded: set = field(default_factory=set)
    attempts: list = field(default_factory=list)
    last_error: FFPlanError | None = None
    guard: float = float("inf")
    problem_name: str | None = None   # the shipped problem asked for (checked by verify=True)
    sent_t: float = 0.0                # time.monotonic() the current attempt was sent [s]
    zenoh_timeout: bool = False        # the current attempt's query got Zenoh's timeout reply
    verifying: bool = False            # a plan came back and the client is checking it
