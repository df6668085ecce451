"""``strata view``: a live Foxglove WebSocket server on a running bus
(:mod:`controller.peers.view_peer`)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from controller.commands._common import EXIT_FAILED, bus_args, config_args, load_cfg, port


def cmd_view(args: argparse.Namespace) -> int:
    from controller.doctor import endpoints
    from controller.peers import view_peer
    from controller.run import bus_file

    cfg = load_cfg(args)
    robot = cfg.robot.id
    bus = endpoints(cfg, args.connect, args.zenoh_config)
    if bus is None:
        print(
            f"strata view: no running strata found for robot {robot!r} (no {bus_file(robot)}); "
            "start one (strata run) or pass --connect tcp/HOST:PORT or --zenoh-config FILE",
            file=sys.stderr,
        )
        return EXIT_FAILED
    robot_time = None
    try:  # a local strata run says its time base in its bus file
        robot_time = json.loads(bus_file(robot).read_text())["time_base"] == "robot"
    except (OSError, ValueError, KeyError, TypeError):
        pass

    def ready(url: str) -> None:
        print(
            f"strata view: serving robot {robot} to Foxglove on {url} (Open connection -> "
            "Foxglove WebSocket); Ctrl-C stops",
            file=sys.stderr,
            flush=True,
        )

    def receiving(after_s: float | None) -> None:
        if after_s is None:
            msg = (
                f"strata view: nothing from robot {robot} for {view_peer.QUIET_WARN_S:g} s; "
                "is it running (strata doctor)?"
            )
        else:
            msg = f"strata view: receiving robot {robot}'s messages ({after_s:.1f} s to join)"
        print(msg, file=sys.stderr, flush=True)

    return view_peer.run(
        cfg,
        bus,
        host=args.host,
        port=args.port,
        on_ready=ready,
        on_receiving=receiving,
        robot_time=robot_time,
    )


def view_arguments(p: argparse.ArgumentParser, prefix: str = "") -> None:
    """``--port`` / ``--host`` (``--view-port`` / ``--view-host`` on ``strata run``)."""
    from controller.liveview import DEFAULT_PORT

    p.add_argument(
        f"--{prefix}port",
        type=port,
        default=DEFAULT_PORT,
        help=f"the Foxglove WebSocket server's TCP port (default {DEFAULT_PORT}; 0: any free)",
    )
    p.add_argument(
        f"--{prefix}host",
        default="127.0.0.1",
        help="the address to serve on (default 127.0.0.1: this machine only; 0.0.0.0 "
        "opens it to every network: anyone who reaches it sees the cameras)",
    )


def register(sub: Any) -> None:
    v = sub.add_parser(
        "view",
        help="watch a running robot live in Foxglove (a WebSocket server on the bus)",
        description="Join a running bus (the one `strata run` left in its bus file, or "
        "--connect / --zenoh-config) and serve every channel to Foxglove over WebSocket, "
        "with the recorder's schemas: in Foxglove, Open connection -> Foxglove WebSocket "
        "-> ws://127.0.0.1:8765. Load the layout deploy/foxglove/strata-layout.json "
        "(docs/logs.md).",
    )
    config_args(v)
    bus_args(v)
    view_arguments(v)
    v.set_defaults(func=cmd_view)
