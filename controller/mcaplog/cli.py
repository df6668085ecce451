"""``strata log info`` and ``strata log recover``: argparse wiring.

The top-level CLI does::

    log = sub.add_parser("log")
    controller.mcaplog.cli.register(log.add_subparsers(dest="log_cmd", required=True))
    ...
    return args.func(args)

Each ``func(args) -> int`` returns the exit code: 0 on success, 1 for a bad or
unfinished file (one ``error:`` line on stderr, never a traceback).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from controller.mcaplog.errors import LogError


def register(subparsers: Any) -> None:
    """Add the ``info`` and ``recover`` sub-commands to ``subparsers``."""
    p = subparsers.add_parser(
        "info", help="what an MCAP file holds (any MCAP file)",
        description="Duration, channels (topic, schema, encoding, message count and rate), "
                    "metadata, attachments, and whether the file was finished.")
    p.add_argument("file", help="an MCAP file")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--scan", action="store_true",
                   help="ignore the summary: read every record and check chunk CRCs")
    p.set_defaults(func=run_info)

    p = subparsers.add_parser(
        "recover", help="rewrite an unfinished log from its complete chunks",
        description="Read FILE in order as far as its records are whole and write every "
                    "message of every complete chunk, with schemas, channels and metadata, "
                    "to a new finished file OUT.")
    p.add_argument("file", help="the damaged MCAP file")
    p.add_argument("-o", "--output", required=True, help="the recovered MCAP file to write")
    p.set_defaults(func=run_recover)


def run_info(args: argparse.Namespace) -> int:
    from controller.mcaplog.info import main_info

    code, out, err = main_info(args.file, as_json=args.json, scan_all=args.scan)
    if out:
        print(out)
    if err:
        print(f"strata log info: {err}", file=sys.stderr)
    return code


def run_recover(args: argparse.Namespace) -> int:
    from controller.mcaplog.recover import recover

    try:
        report = recover(args.file, args.output)
    except LogError as e:
        print(f"strata log recover: error: {e}", file=sys.stderr)
        return 1
    print(report.summary())
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m controller.mcaplog info FILE`` (the same as ``strata log info FILE``)."""
    parser = argparse.ArgumentParser(prog="strata log")
    register(parser.add_subparsers(dest="log_cmd", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))
