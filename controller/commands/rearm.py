"""``strata rearm``: ask the hal peer to clear its drive's faults (a user action after
fixing their cause; nothing restarts)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from controller.commands._common import bus_args, config_args, load_cfg, running_bus, seconds


def cmd_rearm(args: argparse.Namespace) -> int:
    from controller.bus import Node

    cfg = load_cfg(args)
    bus = running_bus(cfg, args)
    with Node("rearm", cfg.robot.id, bus) as node:
        answer = node.ask("wheels/rearm", args.timeout)
        if answer is not None:
            print(
                f"drive: {answer.get('health', 'unknown')}"
                + (f", fault: {answer['fault']}" if answer.get("fault") else "")
                + (f"; rearm failed: {answer['error']}" if answer.get("error") else "")
            )
            return 0 if not answer.get("error") and answer.get("health") == "ready" else 1
    print(
        f"no hal peer answered on {node.key('wheels/rearm')} within {args.timeout:g} s",
        file=sys.stderr,
    )
    return 1


def register(sub: Any) -> None:
    ra = sub.add_parser("rearm", help="clear the wheel drive's faults (after fixing their cause)")
    config_args(ra)
    bus_args(ra)
    ra.add_argument("--timeout", type=seconds, default=5.0, help="seconds to wait for the hal peer")
    ra.set_defaults(func=cmd_rearm)
