"""``ffplan cases random|grid`` and ``ffplan batch``.

::

    ffplan cases random --problem planar3-reach --n 50 --seed 1 [--in-piw] -o cases.jsonl
    ffplan cases grid --problem planar3-reach --key goal.ee_position --values '[[1,0],[1.2,0]]' -o grid.jsonl
    ffplan batch INPUT... --out DIR [--workers N] [--remote ENDPOINT] [--timeout S] [--json] [--set k=v ...]
                 [--retry-failed] [--force]

An INPUT is a case file (``*.jsonl``, one case per line), a problem file
(``*.toml`` / ``*.json``) or a problem name.  DIR records the batch's settings
(``batch-settings.json``: ``--set``, ``--timeout``, problem file contents, the
ffplan version, ...); a rerun with other settings is refused (exit 2, naming
each difference) unless ``--force``, which plans every case again.  Exit code
of ``batch``: 0 when every case is solved and every input line was read, 1 when
some case failed or a line was bad, 2 on a usage error, 130 when interrupted
(rerun the same command to finish).
"""
from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from pathlib import Path

from ffplan.planner.batch.casefile import LineError, read_case_file, write_case_file
from ffplan.planner.batch.cases import CASE_ID_ALLOWED, Case, is_problem_path, make_case, with_settings
from ffplan.planner.batch.generate import grid_cases, random_cases
from ffplan.planner.batch.report import format_summary
from ffplan.planner.batch.runner import DEFAULT_SOLVER, KILL_GRACE_S, BatchOptions
from ffplan.planner.batch.runner import run_batch as run_cases
from ffplan.planner.errors import FFPlanError, InvalidRequestError, ServiceUnavailableError
from ffplan.planner.problem.loading import load_problem, parse_set
from ffplan.service.client import PlanClient

log = logging.getLogger(__name__)

CASE_FILE_SUFFIXES = (".jsonl", ".ndjson")
LINE_ERROR_CODES = ("INVALID_REQUEST", "INVALID_PROBLEM", "UNKNOWN_PROBLEM")


def add_parser(sub) -> None:
    pc = sub.add_parser("cases", help="make case sets (JSON Lines) for ffplan batch",
                        description="Make case sets for `ffplan batch`: one JSON object per line "
                                    '{"problem": NAME, "overrides": {...}, "id": ...}. The id names the '
                                    "case's output files; in a hand-written line it is optional (computed "
                                    f"from the problem and overrides when left out) and must be {CASE_ID_ALLOWED}, "
                                    "unique within the batch's input.")
    csub = pc.add_subparsers(dest="cases_command", metavar="KIND")
    r = csub.add_parser("random", help="random reachable end-effector goals",
                        description="Random joint angles inside the limits -> forward kinematics with the "
                                    "system CM fixed (free-floating) -> goal.ee_position overrides.")
    r.add_argument("--problem", required=True, help="problem name or file")
    r.add_argument("--n", type=int, default=50, help="number of cases (default 50)")
    r.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    r.add_argument("--in-piw", action="store_true", help="keep only goals inside the path-independent workspace")
    r.add_argument("--min-distance", type=float, default=0.05,
                   help="minimum distance of a goal from the start end effector [m] (default 0.05)")
    r.add_argument("-o", "--output", help="write the cases here (default: stdout)")
    r.set_defaults(func=run_cases_random)
    g = csub.add_parser("grid", help="a grid over override keys",
                        description="Cartesian product over one or more --key/--values pairs.")
    g.add_argument("--problem", required=True, help="problem name or file")
    g.add_argument("--key", action="append", required=True, help="dotted override key, e.g. goal.ee_position")
    g.add_argument("--values", action="append", required=True, help="JSON list of values for the matching --key")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override for every case")
    g.add_argument("-o", "--output", help="write the cases here (default: stdout)")
    g.set_defaults(func=run_cases_grid)
    pc.set_defaults(func=lambda a: (pc.print_help(sys.stderr), 2)[1])

    b = sub.add_parser("batch", help="plan many cases in parallel, resumable",
                       description="Plan every case of the INPUTs in worker processes (or on the planning "
                                   "service with --remote). Writes DIR/<case id>.plan.json per solved case, "
                                   "DIR/<case id>.error.json per failed case, DIR/summary.csv and summary.json, "
                                   "and records its settings in DIR/batch-settings.json. Rerunning the same "
                                   "command skips cases whose plan exists and replays, and known failures; a "
                                   "rerun with other settings (--set, --timeout, problem files, ffplan version) "
                                   "is refused unless --force.")
    b.add_argument("inputs", nargs="+", metavar="INPUT", help="case file (.jsonl), problem file or problem name")
    b.add_argument("--out", required=True, help="output folder")
    b.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: os.cpu_count(); 0 = in this process)")
    b.add_argument("--remote", metavar="ENDPOINT", help="plan on the Zenoh service at ENDPOINT instead")
    b.add_argument("--discovery-timeout", type=float, default=5.0, metavar="S",
                   help="with --remote: wait this long for a first live node [s] (default 5)")
    b.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="time budget per case [s]; a worker still busy S + grace later is killed")
    b.add_argument("--kill-grace", type=float, default=KILL_GRACE_S, help=argparse.SUPPRESS)
    b.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override for every case")
    b.add_argument("--json", action="store_true", help="print the summary as JSON (stdout)")
    b.add_argument("--no-resume", action="store_true", help="plan every case again")
    b.add_argument("--retry-failed", action="store_true",
                   help="plan again the cases that failed in an earlier run (INFEASIBLE, TIMEOUT, ...); "
                        "by default a rerun keeps them")
    b.add_argument("--force", action="store_true",
                   help="plan into an --out planned with other settings: every case is planned again and "
                        "the new settings are recorded")
    b.add_argument("--no-warm-start", action="store_true",
                   help="every case from its own seed (outcome independent of the order of the cases)")
    b.add_argument("--no-progress", action="store_true", help="no progress output on stderr")
    b.add_argument("--solver", default=DEFAULT_SOLVER, help=argparse.SUPPRESS)   # tests: module:function
    b.set_defaults(func=run_batch)


# --------------------------------------------------------------------------------------------------
def _parse_set(items: list[str]) -> dict:
    """``--set KEY=VALUE`` items -> overrides (``{}`` when none)."""
    return parse_set(items) if items else {}


def _emit_cases(cases, output: str | None) -> int:
    text = write_case_file(output, cases)
    if output:
        print(f"wrote {len(cases)} cases to {output}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def run_cases_random(args) -> int:
    if args.n < 1:
        raise InvalidRequestError("--n must be at least 1", field="n", value=args.n, allowed=">= 1")
    cases = random_cases(args.problem, args.n, args.seed, in_piw=args.in_piw, min_distance=args.min_distance)
    return _emit_cases(cases, args.output)


def run_cases_grid(args) -> int:
    if len(args.key) != len(args.values):
        raise InvalidRequestError("give one --values per --key", field="values", value=len(args.values),
                                  allowed=str(len(args.key)))
    vals = []
    for k, v in zip(args.key, args.values):
        try:
            vals.append(json.loads(v))
        except json.JSONDecodeError as exc:
            raise InvalidRequestError(f"--values for {k} is not JSON: {exc}", field="values", value=v,
                                      allowed="a JSON list, e.g. '[[1,0],[1.2,0]]'") from exc
    cases = grid_cases(args.problem, args.key, vals, base_overrides=_parse_set(args.set))
    return _emit_cases(cases, args.output)


# --------------------------------------------------------------------------------------------------
def validate_case(case: Case) -> None:
    """Load ``case``'s problem with its overrides: a line error (:data:`LINE_ERROR_CODES`) is raised;
    other errors at load are left to the planner (they become the case's answer)."""
    try:
        load_problem(case.problem, case.overrides or None)
    except FFPlanError as exc:
        if exc.code in LINE_ERROR_CODES:
            raise
        log.debug("case %s: %s at load; left to the planner", case.id, exc.code)


def collect_cases(inputs: list[str], set_overrides: dict | None = None):
    """INPUT arguments -> ``(cases, line_errors)``; ``set_overrides`` merged over every case (its id
    stays that of the case without them: :func:`ffplan.planner.batch.cases.with_settings`).

    Raises:
        FFPlanError: a problem name / file given on the command line that does not load.
    """
    cases: list[Case] = []
    errors: list[LineError] = []
    for i, inp in enumerate(inputs, start=1):
        p = Path(inp)
        if p.suffix in CASE_FILE_SUFFIXES:
            cs, es = read_case_file(p, lambda c: validate_case(with_settings(c, set_overrides)))
            cases += [with_settings(c, set_overrides) for c in cs]
            errors += es
            continue
        if is_problem_path(inp) and not p.is_file():
            raise InvalidRequestError(f"input not found: {inp}", field="input", value=inp,
                                      allowed="a case file (.jsonl), a problem file or a problem name")
        case = with_settings(make_case(inp, source=f"argv:{i}"), set_overrides)
        validate_case(case)
        cases.append(case)
    return cases, errors


def open_remote_client(endpoint: str, discovery_timeout_s: float = 5.0) -> PlanClient:
    """A :class:`ffplan.service.client.PlanClient` connected to ``endpoint`` with at least one live
    node: what ``ffplan batch --remote`` plans with (the ``connect`` of
    :func:`ffplan.planner.batch.runner.run_batch`).

    Raises:
        ServiceUnavailableError: no planning node is live at ``endpoint`` within the discovery time.
    """
    client = PlanClient(connect=endpoint, discovery_timeout_s=discovery_timeout_s)
    if not client.wait_for_nodes(1, timeout_s=discovery_timeout_s):
        client.close()
        raise ServiceUnavailableError(f"no ffplan node is live at {endpoint}", field="remote", value=endpoint,
                                      hint="start one with `ffplan serve --listen ENDPOINT`")
    return client


def _sigterm(signum, frame):
    raise KeyboardInterrupt


def run_batch(args) -> int:
    if args.workers is not None and args.workers < 0:
        raise InvalidRequestError("--workers must be >= 0", field="workers", value=args.workers, allowed=">= 0")
    set_overrides = _parse_set(args.set)
    cases, errors = collect_cases(args.inputs, set_overrides)
    for e in errors:
        print(f"ffplan batch: bad line {e}", file=sys.stderr)
    if not cases:
        raise InvalidRequestError("no case to plan", field="input", value=args.inputs,
                                  hint="every input line was bad" if errors else None)
    old = signal.signal(signal.SIGTERM, _sigterm)
    try:
        opts = BatchOptions(out=Path(args.out), workers=args.workers, timeout_s=args.timeout, remote=args.remote,
                            solver=args.solver, resume=not args.no_resume, retry_failed=args.retry_failed,
                            force=args.force, set_overrides=set_overrides, kill_grace_s=args.kill_grace,
                            progress=not args.no_progress, discovery_timeout_s=args.discovery_timeout,
                            warm_start=not args.no_warm_start)
        summary = run_cases(cases, opts, input_errors=errors, connect=open_remote_client)
    finally:
        signal.signal(signal.SIGTERM, old)
    if args.json:
        print(json.dumps(summary, indent=1, allow_nan=False))
    else:
        print(format_summary(summary))
        print(f"summary: {Path(args.out) / 'summary.csv'}")
    if summary["interrupted"]:
        return 130
    c = summary["counts"]
    return 0 if c["failed"] == 0 and c["input_errors"] == 0 else 1
