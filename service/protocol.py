"""The wire protocol of the ffplan Zenoh service (docs/service.md).

Requests on ``ffplan/plan`` (and ``ffplan/nodes/<id>/plan``) carry one JSON
object::

    {"problem": "<name>" | {inline problem},
     "overrides"?: {...},          # deep-merged over the problem, as ``--set`` does
     "timeout_s"?: s,              # deadline [s] from arrival at the node, also the planner's
                                   # time budget; without it the problem's solver.time_budget_s
                                   # applies and the node's --timeout-default is the hard limit
     "id"?: "<request id>",        # echoed in the reply (attachment / error payload)
     "seed"?: int, "warm_start"?: bool}

A plan comes back as ``query.reply`` with the plan JSON (schema
``ffplan/plan@1``, ``status`` solved or failed); the reply attachment is a
small JSON object ``{"id", "node", "queued_s", "worker_s", "node_s"}``
(request id, serving node, seconds waiting in the queue, inside the worker,
and from arrival to reply at the node).  Anything else comes back as
``query.reply_err`` with::

    {"error": {"code": ..., "message": ..., "field"?: ...}, "id"?: "<request id>"}

Parsing is defensive: the payload is decoded as strict, bounded JSON
(:func:`ffplan.service.strictjson.decode_json`: size and nesting limits, no
``NaN``/``Infinity``, no duplicate keys), then every key and type is checked.
A string ``problem`` must be the *name* of a shipped problem (paths are not
accepted from the network) and, by default, a robot in an inline problem or in
the overrides must be a shipped robot name (no URDF paths on the server's
filesystem).

Error codes: :data:`ERROR_CODES`.  The error object is
:meth:`ffplan.planner.errors.FFPlanError.to_dict`.
"""
from __future__ import annotations

import json
import math
import re
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

from ffplan.planner.errors import (
    BusyError,
    FFPlanError,
    InfeasibleError,
    InvalidRequestError,
    PlanTimeoutError,
    ProblemError,
    ResourceLimitError,
    ServiceUnavailableError,
    SolverFailedError,
    UnknownProblemError,
    UnreachableGoalError,
)
from ffplan.service.strictjson import MAX_DEPTH, MAX_REQUEST_BYTES, decode_json

SCHEMA_PLAN = "ffplan/plan@1"

# --- keys ---------------------------------------------------------------------------------
KEY_PLAN = "ffplan/plan"
KEY_PROBLEMS = "ffplan/problems"
KEY_HEALTH = "ffplan/health"
KEY_NODES = "ffplan/nodes"          # liveliness token ffplan/nodes/<id>


def node_token_key(node_id: str) -> str:
    """Liveliness token of one node: ``ffplan/nodes/<id>``."""
    return f"{KEY_NODES}/{node_id}"


def node_plan_key(node_id: str) -> str:
    """Plan queryable of one node: ``ffplan/nodes/<id>/plan``."""
    return f"{KEY_NODES}/{node_id}/plan"


def node_health_key(node_id: str) -> str:
    """Health queryable of one node: ``ffplan/nodes/<id>/health``."""
    return f"{KEY_NODES}/{node_id}/health"


NODE_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def node_id_from_key(key: str) -> str | None:
    """``ffplan/nodes/<id>[/...]`` -> ``<id>`` (None when the key is not a node key)."""
    parts = str(key).split("/")
    if len(parts) >= 3 and parts[0] == "ffplan" and parts[1] == "nodes" and NODE_ID_RE.match(parts[2]):
        return parts[2]
    return None


# --- limits -------------------------------------------------------------------------------
MAX_ID_LEN = 128
MAX_NAME_LEN = 128
MAX_SEED = 2**32 - 1

ERROR_CODES = ("INVALID_REQUEST", "UNKNOWN_PROBLEM", "INVALID_PROBLEM", "UNREACHABLE_GOAL", "INFEASIBLE",
               "SOLVER_FAILED", "TIMEOUT", "BUSY", "RESOURCE_LIMIT", "INTERNAL")
REQUEST_KEYS = ("problem", "overrides", "timeout_s", "id", "seed", "warm_start")

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_ID_RE = re.compile(r"^[A-Za-z0-9_.:-]+$")

_CODE_CLASSES: dict[str, type[FFPlanError]] = {
    "INVALID_REQUEST": InvalidRequestError, "UNKNOWN_PROBLEM": UnknownProblemError,
    "INVALID_PROBLEM": ProblemError, "UNREACHABLE_GOAL": UnreachableGoalError,
    "INFEASIBLE": InfeasibleError, "SOLVER_FAILED": SolverFailedError, "TIMEOUT": PlanTimeoutError,
    "BUSY": BusyError, "RESOURCE_LIMIT": ResourceLimitError, "UNAVAILABLE": ServiceUnavailableError,
    "INTERNAL": FFPlanError,
}


# --- the plan request ---------------------------------------------------------------------
@dataclass
class PlanRequest:
    """A parsed, type-checked plan request.

    Attributes:
        problem: a shipped problem name or an inline problem (dict).
        overrides: partial problem deep-merged over ``problem`` (or None).
        timeout_s: wall-time budget [s], or None for the server default.
        id: request id chosen by the client (echoed), or None.
        seed: RNG seed for the planner, or None.
        warm_start: whether the planner may warm-start from earlier plans.
    """

    problem: str | dict
    overrides: dict | None = None
    timeout_s: float | None = None
    id: str | None = None
    seed: int | None = None
    warm_start: bool = True

    def to_dict(self) -> dict:
        """The JSON request object (what :func:`encode_request` sends)."""
        d: dict[str, Any] = {"problem": self.problem}
        if self.overrides is not None:
            d["overrides"] = self.overrides
        if self.timeout_s is not None:
            d["timeout_s"] = self.timeout_s
        if self.id is not None:
            d["id"] = self.id
        if self.seed is not None:
            d["seed"] = self.seed
        if self.warm_start is not True:
            d["warm_start"] = self.warm_start
        return d


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_robot(table: dict, where: str, allow_robot_files: bool) -> None:
    if allow_robot_files or "robot" not in table:
        return
    r = table["robot"]
    if not isinstance(r, str):
        raise InvalidRequestError("robot files are not accepted over the service", field=f"{where}.robot",
                                  value=type(r).__name__, allowed="a shipped robot name (string)",
                                  hint="start the node with --allow-robot-files to accept {urdf, root, ee_frame}")
    if not _NAME_RE.match(r) or len(r) > MAX_NAME_LEN:
        raise InvalidRequestError("robot must be a shipped robot name", field=f"{where}.robot",
                                  value=r, allowed="letters, digits, '_', '.', '-' (no paths)")


def parse_plan_request(payload: bytes | bytearray | str | None, *, problems: Collection[str] | None = None,
                       timeout_max: float | None = None, max_bytes: int = MAX_REQUEST_BYTES,
                       max_depth: int = MAX_DEPTH, allow_robot_files: bool = False) -> PlanRequest:
    """Parse and check one plan request payload.

    Args:
        payload: the raw query payload.
        problems: the shipped problem names; a string ``problem`` outside it is
            ``UNKNOWN_PROBLEM`` (None: not checked here).
        timeout_max: largest accepted ``timeout_s`` [s] (None: no maximum).
        max_bytes, max_depth: payload limits.
        allow_robot_files: accept ``robot = {urdf, root, ee_frame}`` tables.

    Raises:
        InvalidRequestError: malformed request (field names the culprit).
        UnknownProblemError: a problem name that is not shipped.
    """
    d = decode_json(payload, max_bytes=max_bytes, max_depth=max_depth)
    if not isinstance(d, dict):
        raise InvalidRequestError("a request must be a JSON object", field="payload",
                                  value=type(d).__name__, allowed='{"problem": ..., "overrides"?, "timeout_s"?}')
    for k in d:
        if k not in REQUEST_KEYS:
            raise InvalidRequestError(f"unknown request key {k!r}", field=k if len(k) <= 64 else k[:64],
                                      value=k, allowed=", ".join(REQUEST_KEYS))
    if "problem" not in d:
        raise InvalidRequestError("missing key 'problem'", field="problem",
                                  allowed="a shipped problem name or an inline problem object")
    prob = d["problem"]
    if isinstance(prob, str):
        if not prob or len(prob) > MAX_NAME_LEN or not _NAME_RE.match(prob) or prob.endswith(".toml"):
            raise InvalidRequestError("problem must be the name of a shipped problem", field="problem",
                                      value=prob, allowed="letters, digits, '_', '.', '-' (no paths); "
                                      "or an inline problem object")
        if problems is not None and prob not in problems:
            raise UnknownProblemError(f"unknown problem {prob!r}", field="problem", value=prob,
                                      allowed=", ".join(sorted(problems)))
    elif isinstance(prob, dict):
        _check_robot(prob, "problem", allow_robot_files)
    else:
        raise InvalidRequestError("problem must be a name or an inline problem", field="problem",
                                  value=type(prob).__name__, allowed="string | object")

    overrides = d.get("overrides")
    if overrides is not None:
        if not isinstance(overrides, dict):
            raise InvalidRequestError("overrides must be an object", field="overrides",
                                      value=type(overrides).__name__, allowed="a partial problem object")
        _check_robot(overrides, "overrides", allow_robot_files)

    timeout = d.get("timeout_s")
    if timeout is not None:
        if not _is_number(timeout):
            raise InvalidRequestError("timeout_s must be a number", field="timeout_s",
                                      value=type(timeout).__name__, allowed="seconds > 0")
        try:
            timeout = float(timeout)
        except OverflowError:
            timeout = math.inf
        if not (math.isfinite(timeout) and timeout > 0):
            raise InvalidRequestError("timeout_s must be positive and finite", field="timeout_s",
                                      value=timeout, allowed="seconds > 0")
        if timeout_max is not None and timeout > timeout_max:
            raise InvalidRequestError("timeout_s exceeds the node's maximum", field="timeout_s",
                                      value=timeout, allowed=f"(0, {timeout_max:g}] s")

    rid = d.get("id")
    if rid is not None:
        if not isinstance(rid, str) or not rid or len(rid) > MAX_ID_LEN or not _ID_RE.match(rid):
            raise InvalidRequestError("id must be a short token", field="id",
                                      value=rid if isinstance(rid, str) else type(rid).__name__,
                                      allowed=f"1..{MAX_ID_LEN} of letters, digits, '_', '.', ':', '-'")

    seed = d.get("seed")
    if seed is not None:
        if not isinstance(seed, int) or isinstance(seed, bool) or not (0 <= seed <= MAX_SEED):
            raise InvalidRequestError("seed must be an integer", field="seed",
                                      value=seed if _is_number(seed) else type(seed).__name__,
                                      allowed=f"0 .. {MAX_SEED}")

    warm = d.get("warm_start", True)
    if not isinstance(warm, bool):
        raise InvalidRequestError("warm_start must be true or false", field="warm_start",
                                  value=type(warm).__name__, allowed="true | false")

    return PlanRequest(problem=prob, overrides=overrides, timeout_s=timeout, id=rid, seed=seed,
                       warm_start=warm)


def encode_request(problem: str | dict, overrides: dict | None = None, *, timeout_s: float | None = None,
                   request_id: str | None = None, seed: int | None = None,
                   warm_start: bool = True) -> bytes:
    """The JSON payload of a plan request (strict JSON; raises ValueError on NaN)."""
    req = PlanRequest(problem=problem, overrides=overrides, timeout_s=timeout_s, id=request_id, seed=seed,
                      warm_start=warm_start)
    return json.dumps(req.to_dict(), allow_nan=False, separators=(",", ":")).encode()


# --- errors -------------------------------------------------------------------------------
def error_object(exc: BaseException | dict) -> dict:
    """``{"code", "message", "field"?}`` for an exception (non-ffplan ones are INTERNAL)."""
    if isinstance(exc, dict):
        d = {"code": str(exc.get("code", "INTERNAL")), "message": str(exc.get("message", ""))}
        if exc.get("field") is not None:
            d["field"] = str(exc["field"])
        return d
    if isinstance(exc, FFPlanError):
        return exc.to_dict()
    return {"code": "INTERNAL", "message": f"{type(exc).__name__}: {exc}"}


def error_payload(exc: BaseException | dict, request_id: str | None = None) -> bytes:
    """The ``reply_err`` payload: ``{"error": {...}, "id"?}`` as JSON bytes."""
    d: dict[str, Any] = {"error": error_object(exc)}
    if request_id is not None:
        d["id"] = request_id
    return json.dumps(d, allow_nan=False).encode()


def parse_error_payload(data: bytes | str) -> dict:
    """Client side: the error object of a ``reply_err`` payload.

    A payload that is not of the documented shape becomes an INTERNAL error
    object quoting (the start of) the payload.
    """
    try:
        d = json.loads(data)
        e = d["error"]
        if isinstance(e, dict) and isinstance(e.get("code"), str):
            out = error_object(e)
            if isinstance(d.get("id"), str):
                out["id"] = d["id"]
            return out
    except (ValueError, TypeError, KeyError):
        pass
    text = data.decode("utf-8", "replace") if isinstance(data, (bytes, bytearray)) else str(data)
    return {"code": "INTERNAL", "message": f"malformed error reply: {text[:200]}"}


def exception_from_error(err: dict) -> FFPlanError:
    """The typed exception for an error object (code -> class; unknown codes -> INTERNAL)."""
    cls = _CODE_CLASSES.get(err.get("code", "INTERNAL"), FFPlanError)
    exc = cls(str(err.get("message", "")))
    exc.field = err.get("field")
    if cls is FFPlanError and err.get("code") not in (None, "INTERNAL"):
        exc.code = str(err["code"])
    return exc


def parse_reply_info(attachment: bytes | None) -> dict:
    """Client side: the plan reply's attachment as a dict (``{}`` when absent or not JSON)."""
    if not attachment:
        return {}
    try:
        d = json.loads(attachment)
    except ValueError:
        return {}
    return d if isinstance(d, dict) else {}
