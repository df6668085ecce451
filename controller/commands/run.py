"""``strata run``: start the peers, run for a while, stop them, keep the log."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from controller.commands._common import config_args, load_cfg

if TYPE_CHECKING:
    from controller.config import StrataConfig


def run_config(args: argparse.Namespace) -> StrataConfig:
    """The config with the flags that were given over it: ``--backend``,
    ``--can-interface`` (``virtual`` also starts the emulated ODrive) and
    ``--can-channel``; a flag not given leaves the config's value (a file's
    ``hal.backend = "can"`` is not replaced by a default)."""
    cfg = load_cfg(args)
    if args.backend is not None:
        cfg.hal.backend = args.backend
    if args.can_interface is not None:
        cfg.can.interface = args.can_interface
        if args.can_interface == "virtual":
            cfg.can.emulate = True
    if args.can_channel is not None:
        cfg.can.channel = args.can_channel
    return cfg


def cmd_run(args: argparse.Namespace) -> int:
    from controller.run import run_stack

    cfg = run_config(args)
    record = Path(args.record) if args.record else None
    print(
        f"strata run: backend {cfg.hal.backend}, seed {cfg.seed}, robot {cfg.robot.id}, "
        f"{args.explore:g} s of robot time"
        + (f", config {args.config}" if args.config else ", default config"),
        file=sys.stderr,
    )
    res = run_stack(cfg, seconds=args.explore, record=record, progress=not args.quiet)
    print(
        f"{res.ticks} ticks in {res.wall_s:.1f} s wall, start-up included "
        f"({res.steady_ticks_per_s:.0f} ticks/s once running); peer logs in {res.log_dir}",
        file=sys.stderr,
    )
    if record:
        print(f"log: {record}")
    if res.exit_codes.get("run") == 130:  # Ctrl-C: run_stack stopped the peers
        print("strata run: interrupted", file=sys.stderr)
        return 130
    if not res.ok:
        print(f"strata run: a peer failed: {res.exit_codes}", file=sys.stderr)
        return 1
    return 0


def register(sub: Any) -> None:
    r = sub.add_parser("run", help="start the peers, run for a while, stop them, keep the log")
    config_args(r)
    r.add_argument(
        "--backend", choices=["sim", "can"], help="hardware backend (default from config: sim)"
    )
    r.add_argument(
        "--explore",
        type=float,
        default=30.0,
        metavar="SECONDS",
        help="robot time to run the random explorer, s (default 30)",
    )
    r.add_argument("--record", metavar="FILE.mcap", help="log every message to this MCAP file")
    r.add_argument(
        "--can-interface",
        help="python-can interface for --backend can (default from config: socketcan; "
        "virtual: with an emulated ODrive)",
    )
    r.add_argument("--can-channel", help="CAN channel (default from config: can0)")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)
