"""``ffplan serve`` and ``ffplan query`` (registered by :mod:`ffplan.planner.cli.main`).

``ffplan serve`` runs a planning node (:mod:`ffplan.service.server`) until SIGTERM /
Ctrl-C; it prints one line ``ffplan serve: node <id> ready ...`` on stdout
when it takes requests.

``ffplan query PROBLEM`` sends one request through :class:`ffplan.service.client.PlanClient`
(discovery, least-loaded choice, fail-over), prints the summary of ``ffplan
plan`` (or the plan JSON with ``--json``) and writes the plan with ``-o``.  Exit codes: 0 solved,
1 the plan came back ``failed`` (its error code and message are printed),
2 an error reply (code and message printed, e.g. ``TIMEOUT``, ``BUSY``,
``UNKNOWN_PROBLEM``), no reachable node (``UNAVAILABLE``) or, with ``--verify``, no plan that
passed the client's own check (``VERIFICATION_FAILED``).  ``ffplan serve`` on a port that another
process holds exits 2 with ``ADDRESS_IN_USE``.
"""
from __future__ import annotations

import json
import logging
import math
import os
import sys
import tomllib
from pathlib import Path

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.pool import DEFAULT_TARGET
from ffplan.planner.problem.loading import parse_set
from ffplan.planner.results.plan import Plan, write_json_atomic
from ffplan.planner.results.summary import plan_summary
from ffplan.service import protocol, server
from ffplan.service.client import PlanClient
from ffplan.service.zconfig import DEFAULT_LISTEN, build_config

log = logging.getLogger(__name__)


def add_parser(subparsers) -> None:
    s = subparsers.add_parser(
        "serve", help="run a planning node on Zenoh",
        description="Serve plans on Zenoh: keys ffplan/plan, ffplan/problems, ffplan/health, "
                    "ffplan/nodes/<id>/plan|health and the liveliness token ffplan/nodes/<id>. "
                    "Solves run in worker processes; SIGTERM / Ctrl-C answers what is in flight and exits 0.")
    s.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help=f"Zenoh endpoint to listen on (repeatable; default {DEFAULT_LISTEN} "
                        "unless --config gives one)")
    s.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to: another node or a router (repeatable)")
    s.add_argument("--config", metavar="FILE", help="Zenoh JSON5 config file (TLS, user/password, access control)")
    s.add_argument("--mode", choices=("peer", "router", "client"), default=None,
                   help="Zenoh session mode (default: peer, or the config file's)")
    s.add_argument("--scouting", action="store_true", help="enable Zenoh multicast scouting (off by default)")
    s.add_argument("--node-id", metavar="ID", help="node id in ffplan/nodes/<id> (default: the Zenoh session id)")
    s.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                   help=f"worker processes (default: {os.cpu_count() or 1}, the machine's cores)")
    s.add_argument("--queue", type=int, default=server.DEFAULT_QUEUE, metavar="N",
                   help=f"waiting requests beyond the busy workers; more get BUSY (default {server.DEFAULT_QUEUE})")
    s.add_argument("--timeout-default", type=float, default=server.DEFAULT_TIMEOUT_S, metavar="S",
                   help=f"timeout_s of requests that give none [s] (default {server.DEFAULT_TIMEOUT_S:g})")
    s.add_argument("--timeout-max", type=float, default=server.DEFAULT_TIMEOUT_MAX_S, metavar="S",
                   help=f"largest timeout_s accepted [s] (default {server.DEFAULT_TIMEOUT_MAX_S:g})")
    s.add_argument("--grace", type=float, default=server.DEFAULT_GRACE_S, metavar="S",
                   help=f"on shutdown, how long in-flight solves may finish [s] (default {server.DEFAULT_GRACE_S:g})")
    s.add_argument("--max-request-bytes", type=int, default=protocol.MAX_REQUEST_BYTES, metavar="B",
                   help=f"request payload limit (default {protocol.MAX_REQUEST_BYTES})")
    s.add_argument("--max-tasks-per-worker", type=int, default=None, metavar="N",
                   help="recycle a worker process after N solves (default: never)")
    s.add_argument("--allow-robot-files", action="store_true",
                   help="accept inline robots {urdf, root, ee_frame} (URDF paths on this machine)")
    s.add_argument("--warm", nargs="?", const="all", default=None, metavar="NAMES",
                   help="before announcing the node, plan each shipped problem (or the comma-separated NAMES) "
                        "once per worker, so first requests do not pay for the analyses and NLP builds; "
                        "ffplan/health says state 'warming' meanwhile, then 'ready'")
    s.add_argument("--target", default=DEFAULT_TARGET, metavar="MODULE:FUNCTION",
                   help=f"solve function run by the workers (default {DEFAULT_TARGET})")
    s.set_defaults(func=run_serve)

    q = subparsers.add_parser(
        "query", help="ask the Zenoh planning service for a plan",
        description="Send one plan request to a live ffplan node (least loaded; fails over to another node "
                    "if the chosen one disappears). Exit 0: solved; 1: the plan failed; 2: an error reply.")
    q.add_argument("problem", metavar="PROBLEM", help="a shipped problem name, or a .toml/.json file sent inline")
    q.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint of a node or router (repeatable; default tcp/127.0.0.1:7447)")
    q.add_argument("--config", metavar="FILE", help="Zenoh JSON5 config file (e.g. user/password credentials)")
    q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a problem field, e.g. goal.ee_position=[1.2,0.4] (repeatable)")
    q.add_argument("-o", "--output", metavar="PLAN.json", help="write the plan JSON here")
    q.add_argument("--timeout", type=float, default=None, metavar="S", help="timeout_s of the request [s]")
    q.add_argument("--seed", type=int, default=None, help="planner RNG seed (solver.seed)")
    q.add_argument("--no-warm-start", action="store_true",
                   help="the node must not start from a previously solved plan of the same shape")
    q.add_argument("--node", metavar="ID", help="send to this node only (no fail-over)")
    q.add_argument("--strategy", choices=("least-loaded", "p2c"), default="least-loaded",
                   help="how to choose among several nodes (default least-loaded)")
    q.add_argument("--discovery-timeout", type=float, default=5.0, metavar="S",
                   help="how long to wait for a live node [s] (default 5)")
    q.add_argument("--verify", action="store_true",
                   help="check the plan on this machine before accepting it (schema, problem, shipped robot, the "
                        "independent replay of `ffplan verify`); a plan that fails is VERIFICATION_FAILED and "
                        "the request goes to another node")
    q.add_argument("--json", action="store_true", help="print the plan JSON on stdout instead of the summary")
    q.set_defaults(func=run_query)


# --------------------------------------------------------------------------------------------
def run_serve(args) -> int:
    conf = build_config(listen=args.listen, connect=args.connect, config_file=args.config,
                               scouting=args.scouting, mode=args.mode)
    level = logging.getLogger().getEffectiveLevel()

    def ready(node) -> None:
        listen = conf.get_json("listen/endpoints")
        warmed = f"; warmed {', '.join(f'{k} ({v})' for k, v in node.health()['warm'].items())}" \
            if node.health()["warm"] else ""
        print(f"ffplan serve: node {node.node_id} ready; {node.pool.n_workers} workers; listening on {listen}; "
              f"keys ffplan/plan, ffplan/nodes/{node.node_id}/plan{warmed}", flush=True)

    code = server.serve(conf, on_ready=ready, grace_s=args.grace, node_id=args.node_id, workers=args.workers,
                        queue=args.queue, timeout_default=args.timeout_default, timeout_max=args.timeout_max,
                        target=args.target, max_request_bytes=args.max_request_bytes,
                        allow_robot_files=args.allow_robot_files,
                        max_tasks_per_worker=args.max_tasks_per_worker, worker_log_level=level,
                        warm=None if args.warm is None else [w.strip() for w in args.warm.split(",") if w.strip()])
    print("ffplan serve: stopped", flush=True)
    return code


def _problem_arg(text: str):
    """A shipped name stays a name; a .toml / .json file is read and sent inline."""
    p = Path(text)
    if text.endswith((".toml", ".json")) or ("/" in text and p.exists()):
        if not p.is_file():
            raise InvalidRequestError(f"problem file not found: {text}", field="problem", value=text)
        try:
            if text.endswith(".json"):
                return json.loads(p.read_text())
            with open(p, "rb") as f:
                d = tomllib.load(f)
            d.setdefault("name", p.stem)
            return d
        except (OSError, ValueError) as exc:
            raise InvalidRequestError(f"cannot read problem file {text}: {exc}", field="problem",
                                      value=text) from None
    return text


def run_query(args) -> int:
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        raise InvalidRequestError("--timeout must be a positive number of seconds", field="--timeout",
                                  value=args.timeout)
    overrides = parse_set(args.set) if args.set else None
    problem = _problem_arg(args.problem)
    with PlanClient(connect=args.connect, config_file=args.config, strategy=args.strategy,
                    discovery_timeout_s=args.discovery_timeout, verify=args.verify) as client:
        reply = client.plan(problem, overrides, timeout_s=args.timeout, seed=args.seed, node=args.node,
                            warm_start=not args.no_warm_start)
    plan = reply.plan
    if args.output:
        write_json_atomic(args.output, plan)      # the plan JSON exactly as the node sent it
    if args.json:
        print(json.dumps(plan, allow_nan=False))
    else:
        print(plan_summary(Plan.from_dict(plan)))
        hops = " -> ".join(f"{a['node']} ({a['outcome']})" for a in reply.attempts)
        print(f"  served by node {reply.node} in {reply.elapsed_s:.3f} s"
              + (f" (attempts: {hops})" if len(reply.attempts) > 1 else ""))
        if args.verify:
            print("  verified on this machine: schema, problem, goal and start, shipped robot"
                  + (", independent replay" if plan.get("status") == "solved" else " (a failed plan: no trajectory to replay)"))
        if args.output:
            print(f"  plan written to {args.output}")
    if plan.get("status") != "solved":
        e = plan.get("error") or {}
        print(f"ffplan query: plan failed: {e.get('code', 'SOLVER_FAILED')}: {e.get('message', '')}",
              file=sys.stderr)
        return 1
    return 0
