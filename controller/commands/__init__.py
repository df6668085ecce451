"""The ``strata`` command line: the only place argparse lives.

One module per command (``run``, ``view``, ``node``, ``doctor``, ``target``, ``stop``,
``rearm``, ``demo``, ``train`` and ``train-sim``, ``evaluate``, ``sweep``, ``log``), each
with ``register(subparsers)`` adding its
parser and a ``cmd_*(args) -> int``; below them only plain functions and dataclasses.
:func:`main` sets up logging once and applies the exit codes: 0 done, 1 failed, 2 a
usage or config error (argparse's own, or any :class:`~hal.errors.StrataError`), 130
interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import NoReturn

from controller.commands._common import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    error_exit_code,
    setup_logging,
)
from hal.errors import StrataError

#: the command modules, in the order ``strata --help`` lists them
COMMANDS = (
    "run",
    "view",
    "node",
    "doctor",
    "target",
    "stop",
    "rearm",
    "demo",
    "evaluate",
    "train",
    "sweep",
    "log",
)


DESCRIPTION = """\
Strata: a robot controller for robot learning. A two-wheeled robot with a wide-angle
and an omnidirectional camera learns, layer by layer, to reach a target from what its
cameras see (Takahashi & Asada's multi-layered reinforcement learning), on a PyBullet
simulator or on a real robot with ODrive drives over CAN. Its parts are Zenoh peers;
every message on the bus can be kept in an MCAP log and watched live in Foxglove."""

EPILOG = """\
first steps:
  strata run --explore 30 --record runs/first.mcap   30 s of robot time, logged
  strata log info runs/first.mcap                    what the log holds
  strata run --explore 60 --view                     watch it live in Foxglove
  strata demo --out strata-demo                      the paper's experiment, with a report

exit codes: 0 done, 1 failed, 2 usage or config error, 130 stopped by Ctrl-C.
`strata COMMAND --help` for each command; README.md and docs/ for the details."""


class Parser(argparse.ArgumentParser):
    """argparse with a one-line usage error (``strata run: error: ...``), exit 2; every
    sub-command's parser is one too (argparse makes them of the parent's class)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from controller.mcaplog.writer import software_version

    p = Parser(
        prog="strata",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"strata {software_version()}")
    p.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)"
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    for name in COMMANDS:
        importlib.import_module(f"controller.commands.{name}").register(sub)
    _name_commands(p)
    return p


def _name_commands(parser: argparse.ArgumentParser) -> None:
    """Give every command's parser its own name (``strata log recover``) as the
    ``prog`` default, so :func:`main` heads an error line with the command it came
    from, as argparse does for usage errors."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                child.set_defaults(prog=child.prog)
                _name_commands(child)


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
        print(f"{getattr(args, 'prog', 'strata')}: error: {exc}", file=sys.stderr)
        return error_exit_code(exc)
    except KeyboardInterrupt:
        print("strata: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


__all__ = [
    "COMMANDS",
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_USAGE",
    "build_parser",
    "main",
    "setup_logging",
]
