"""One exception base for ffplan, with specific subclasses.

Every error carries a machine-readable ``code`` (the service's error codes,
docs/plan-format.md), the offending ``field`` and ``value`` where there is one, what is
``allowed`` and a ``hint`` that suggests the fix.
"""
from __future__ import annotations

from typing import Any


class FFPlanError(Exception):
    """Base of every error ffplan raises on purpose."""

    code = "INTERNAL"

    def __init__(self, message: str, *, field: str | None = None, value: Any = None,
                 allowed: str | None = None, hint: str | None = None):
        self.field = field
        self.value = value
        self.allowed = allowed
        self.hint = hint
        parts = [message]
        if field is not None:
            parts.append(f"field: {field}")
        if value is not None:
            v = repr(value)
            parts.append(f"value: {v if len(v) < 120 else v[:117] + '...'}")
        if allowed is not None:
            parts.append(f"allowed: {allowed}")
        if hint is not None:
            parts.append(f"hint: {hint}")
        self.message = message
        super().__init__("; ".join(parts))

    def to_dict(self) -> dict:
        """The ``{"code", "message", "field"?}`` error object of the plan JSON and service."""
        d = {"code": self.code, "message": str(self)}
        if self.field is not None:
            d["field"] = self.field
        return d


class RobotError(FFPlanError):
    """A robot model cannot be loaded or is not physically valid."""

    code = "INVALID_PROBLEM"


class URDFNotFoundError(RobotError):
    """The URDF file does not exist."""


class UnknownRootJointError(RobotError):
    """The root joint is not ``planar`` or ``free-flyer``."""


class FrameNotFoundError(RobotError):
    """The end-effector frame is not in the model."""


class InertiaError(RobotError):
    """A body has a non-positive mass or a non-positive-definite inertia."""


class UnknownRobotError(RobotError):
    """A robot name that is not shipped in ``problems/robots``."""


class InvalidRequestError(FFPlanError):
    """A request (service or CLI) is malformed: not JSON, wrong shape, too big."""

    code = "INVALID_REQUEST"


class ProblemError(FFPlanError):
    """A problem specification is invalid (unknown key, wrong type, out of range)."""

    code = "INVALID_PROBLEM"


class UnknownProblemError(FFPlanError):
    """A problem name that is not shipped in ``problems/``."""

    code = "UNKNOWN_PROBLEM"


class UnreachableGoalError(FFPlanError):
    """The goal lies outside what the robot can reach."""

    code = "UNREACHABLE_GOAL"


class InfeasibleError(FFPlanError):
    """Ipopt reports the OCP locally infeasible."""

    code = "INFEASIBLE"


class SolverFailedError(FFPlanError):
    """Ipopt stopped without a solution, or the replay check failed."""

    code = "SOLVER_FAILED"


class PlanTimeoutError(FFPlanError):
    """The solve exceeded its wall-time budget."""

    code = "TIMEOUT"


class BusyError(FFPlanError):
    """The service queue is full."""

    code = "BUSY"


class PlanFileError(FFPlanError):
    """A plan JSON file is missing, unreadable or not of schema ``ffplan/plan@1``."""

    code = "INVALID_REQUEST"


class ServiceUnavailableError(FFPlanError):
    """Client side of the service: no live planning node answered (none found, all gone)."""

    code = "UNAVAILABLE"


class PlanVerificationError(FFPlanError):
    """Client side of the service: a received plan failed the client's own checks (schema, replay)."""

    code = "VERIFICATION_FAILED"


class AddressInUseError(FFPlanError):
    """``ffplan serve``: the listen endpoint's port is taken by another process."""

    code = "ADDRESS_IN_USE"


class ResourceLimitError(FFPlanError):
    """A solve ran out of the worker's memory cap (``RLIMIT_AS``, :mod:`ffplan.planner.pool.worker`):
    the request is too large for the node; the worker is replaced."""

    code = "RESOURCE_LIMIT"
