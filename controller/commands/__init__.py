"""The ``strata`` command line: the only place argparse lives.

One module per command (``run``, ``node``, ``doctor``, ``rearm``, ``demo``, ``train``
and ``train-sim``, ``evaluate``, ``sweep``, ``log``), each with ``register(subparsers)`` adding its
parser and a ``cmd_*(args) -> int``; below them only plain functions and dataclasses.
:func:`main` sets up logging once and applies the exit codes: 0 done, 1 failed, 2 a
usage or config error (argparse's own, or any :class:`~hal.errors.StrataError`), 130
interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from controller.commands._common import setup_logging
from hal.errors import StrataError

#: the command modules, in the order ``strata --help`` lists them
COMMANDS = ("run", "node", "doctor", "rearm", "demo", "evaluate", "train", "sweep", "log")

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="strata", description="The Strata robot controller.")
    p.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)"
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    for name in COMMANDS:
        importlib.import_module(f"controller.commands.{name}").register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), run the command, return its exit code."""
    args = build_parser().parse_args(argv)
    # a peer's log lines say which peer wrote them, and a peer logs at info at least
    if args.cmd == "node":
        setup_logging(max(args.verbose, 1), args.name)
    else:
        setup_logging(args.verbose)
    try:
        return int(args.func(args) or EXIT_OK)
    except StrataError as exc:
        print(f"strata: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("strata: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


__all__ = ["COMMANDS", "build_parser", "main", "setup_logging"]
