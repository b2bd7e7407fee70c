"""The ``ffplan`` command line.

Each sub-command lives in its own module under :mod:`ffplan.planner.cli` (or
:mod:`ffplan.service.commands`) exposing ``add_parser(subparsers)`` which registers
the parser and sets ``func=run`` where ``run(args) -> int`` is the exit code.
Errors derived from :class:`~ffplan.planner.errors.FFPlanError` are printed as one
line (code and message) with exit code 2; no traceback.  Any other exception is a bug: one
line ``error INTERNAL`` and exit code 1 (``-vv`` shows its traceback).
"""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from ffplan import __version__
from ffplan.planner.errors import FFPlanError

log = logging.getLogger(__name__)

# (module, the sub-commands it registers); a module that is not there yet is skipped.
COMMANDS = [
    ("ffplan.planner.cli.plan", ("plan",)),
    ("ffplan.planner.cli.verify", ("verify",)),
    ("ffplan.planner.cli.analyze", ("analyze",)),
    ("ffplan.planner.cli.compare", ("compare",)),
    ("ffplan.planner.cli.batch", ("batch", "cases")),
    ("ffplan.planner.cli.simulate", ("simulate",)),
    ("ffplan.planner.cli.problems", ("problems",)),
    ("ffplan.planner.cli.export", ("export",)),
    ("ffplan.planner.cli.animate", ("animate",)),
    ("ffplan.planner.cli.view", ("view",)),
    ("ffplan.service.commands", ("serve", "query")),
]


def _command_in(argv: list[str] | None) -> str | None:
    """The sub-command named in ``argv`` (its first word that is not an option), if any."""
    for a in sys.argv[1:] if argv is None else argv:
        if not a.startswith("-"):
            return a
    return None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``ffplan`` parser.  When ``argv`` names a known sub-command only its module is
    imported (so ``ffplan problems`` does not load the solver stack the other commands use);
    otherwise (``--help``, a typo) every command is registered."""
    p = argparse.ArgumentParser(prog="ffplan", description="Optimal-control motion planner for "
                                "free-floating and free-flying space robots.")
    p.add_argument("--version", action="version", version=f"ffplan {__version__}")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-v info, -vv debug)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    name = _command_in(argv)
    chosen = [mod for mod, names in COMMANDS if name in names]
    for mod in chosen or [mod for mod, _ in COMMANDS]:
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name == mod:
                continue
            raise
        m.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    logging.basicConfig(level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except FFPlanError as exc:
        print(f"ffplan {args.command}: error {exc.code}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `ffplan problems | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:   # noqa: BLE001 - a bug, reported in one line (-vv: the traceback)
        if args.verbose >= 2:
            raise
        print(f"ffplan {args.command}: error INTERNAL: {type(exc).__name__}: {exc} "
              "(a bug: please report it; -vv shows the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
