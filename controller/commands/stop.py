"""``strata stop``: the operator's stop. The hal peer stops both wheels the moment the
query arrives (not at the next tick) and refuses torque until ``strata rearm``: the
drive goes to its fault state with the reason "operator stop", shown on wheels/state."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from controller.commands._common import bus_args, config_args, load_cfg, running_bus


def cmd_stop(args: argparse.Namespace) -> int:
    from controller.bus import Node

    cfg = load_cfg(args)
    bus = running_bus(cfg, args)
    with Node("stop", cfg.robot.id, bus) as node:
        ans = node.ask("wheels/stop", args.timeout)
        if ans is not None:
            print(
                f"wheels stopped at tick {ans.get('tick')}: drive {ans.get('health')}; "
                "strata rearm to drive again"
                + (f" (hal peer: {ans['error']})" if ans.get("error") else "")
            )
            return 0 if not ans.get("error") else 1
    print(
        f"no hal peer answered on {node.key('wheels/stop')} within {args.timeout:g} s: "
        "THE WHEELS MAY STILL MOVE (use the robot's power switch)",
        file=sys.stderr,
    )
    return 1


def register(sub: Any) -> None:
    s = sub.add_parser("stop", help="operator stop: zero torque now, refused until strata rearm")
    config_args(s)
    bus_args(s)
    s.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the hal peer")
    s.set_defaults(func=cmd_stop)
