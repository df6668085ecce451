"""``strata log info | recover | plot | replay``: the MCAP log tools (:mod:`controller.mcaplog`).

Each ``run_*(args) -> int`` returns the exit code: 0 on success, 1 for a damaged or
unfinished file, 2 for a file that is not there (or a replay that cannot be done as
asked), each with one ``error:`` line on stderr, never a traceback; 130 for a replay
stopped by Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from controller.commands._common import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    positive,
    seconds_or_zero,
)


def register(sub: Any) -> None:
    """Add ``strata log`` and its sub-commands."""
    lg = sub.add_parser("log", help="MCAP log tools")
    log_commands(lg.add_subparsers(dest="log_cmd", required=True))


def log_commands(subparsers: Any) -> None:
    """Add the ``info``, ``recover``, ``plot`` and ``replay`` sub-commands to ``subparsers``."""
    p = subparsers.add_parser(
        "info",
        help="what an MCAP file holds (any MCAP file)",
        description="Duration, channels (topic, schema, encoding, message count and rate), "
        "metadata, attachments, and whether the file was finished.",
    )
    p.add_argument("file", help="an MCAP file")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument(
        "--scan",
        action="store_true",
        help="ignore the summary: read every record and check chunk CRCs",
    )
    p.set_defaults(func=run_info)

    p = subparsers.add_parser(
        "recover",
        help="rewrite an unfinished log from its complete chunks",
        description="Read FILE in order as far as its records are whole and write every "
        "message of every complete chunk, with schemas, channels and metadata, "
        "to a new finished file OUT.",
    )
    p.add_argument("file", help="the damaged MCAP file")
    p.add_argument("-o", "--output", required=True, help="the recovered MCAP file to write")
    p.set_defaults(func=run_recover)

    p = subparsers.add_parser(
        "plot",
        help="PNGs of what a run did: path, wheels, vision, learner",
        description="Write PNG plots of a finished Strata log into DIR: the robot's and the "
        "ball's path on the field, wheel torques, vision centroids over time and "
        "over each image plane, and (if logged) the learner's activations per "
        "layer and the bottom modules' goals. Prints the files written.",
    )
    p.add_argument("file", help="a finished Strata MCAP log")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="directory for the PNGs")
    p.set_defaults(func=run_plot)

    p = subparsers.add_parser(
        "replay",
        help="republish a log onto Zenoh with its original timing",
        description="Put every message of FILE (or of --topics) back on the bus: original key "
        "expressions, payload bytes unchanged, envelope (sequence, stamp) from the "
        "log. Needs --connect (a peer's listen endpoint), --listen or --zenoh-config.",
    )
    p.add_argument("file", help="a finished MCAP log")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument(
        "--rate",
        type=positive,
        default=1.0,
        help="playback speed, > 0 (default 1.0: as recorded; 2: twice as fast)",
    )
    pace.add_argument(
        "--fast",
        action="store_true",
        help="as fast as the subscribers take it (blocking, nothing dropped)",
    )
    p.add_argument(
        "--topics",
        nargs="+",
        metavar="T",
        help="topics to replay: names (camera/wide/image) or full keys; default all",
    )
    p.add_argument("--listen", help="comma-separated Zenoh endpoints to listen on")
    p.add_argument(
        "--connect", help="comma-separated Zenoh endpoints to connect to (default: $STRATA_CONNECT)"
    )
    p.add_argument(
        "--zenoh-config", help="a Zenoh json5 config file (replaces the loopback default)"
    )
    p.add_argument(
        "--wait",
        type=seconds_or_zero,
        default=10.0,
        metavar="S",
        help="wait up to S s for subscribers before the first put (default 10)",
    )
    p.add_argument(
        "--linger",
        type=seconds_or_zero,
        default=1.0,
        metavar="S",
        help="keep the session open S s after the last put so slow subscribers drain (default 1)",
    )
    p.add_argument(
        "--max-gap",
        type=seconds_or_zero,
        default=5.0,
        metavar="S",
        help="cut longer gaps between messages to S s (default 5)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=run_replay)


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

    report = recover(args.file, args.output)
    print(report.summary())
    return 0


def run_plot(args: argparse.Namespace) -> int:
    from controller.mcaplog.plot import plot_log

    files = plot_log(args.file, args.output)
    for f in files:
        print(f)
    return 0


def run_replay(args: argparse.Namespace) -> int:
    import signal
    import threading

    from controller.bus import bus_from_args
    from controller.mcaplog.replay import replay

    bus = bus_from_args(args.listen, args.connect, args.zenoh_config)
    if not (bus.listen or bus.connect or bus.config_file):
        print(
            "strata log replay: error: nowhere to publish: pass --connect tcp/HOST:PORT (a "
            "peer's listen endpoint), --listen ENDPOINT or --zenoh-config FILE",
            file=sys.stderr,
        )
        return EXIT_USAGE
    stop = threading.Event()
    # Ctrl-C ends the replay between two puts; the session is then closed cleanly.
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    report = replay(  # a log error or a bad --zenoh-config: main's one error line
        args.file,
        bus,
        rate=args.rate,
        fast=args.fast,
        topics=args.topics,
        wait_s=args.wait,
        linger_s=args.linger,
        max_gap_s=args.max_gap,
        progress=not args.quiet,
        stop=stop,
    )
    print(report.summary())
    return EXIT_INTERRUPTED if report.stopped else EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """``python -m controller.mcaplog info FILE`` (the same as ``strata log info FILE``)."""
    from controller.commands import main as strata_main

    return strata_main(["log", *(sys.argv[1:] if argv is None else argv)])
