"""``strata doctor``: which peers are alive, what they publish and how fast."""

from __future__ import annotations

import argparse
from typing import Any

from controller.commands._common import bus_args, config_args, load_cfg, seconds


def cmd_doctor(args: argparse.Namespace) -> int:
    from controller.doctor import DoctorOptions, doctor

    cfg = load_cfg(args)
    opts = DoctorOptions(
        connect=args.connect, zenoh_config=args.zenoh_config, acl=args.acl, seconds=args.seconds
    )
    return doctor(cfg, opts)


def register(sub: Any) -> None:
    d = sub.add_parser("doctor", help="which peers are alive, what they publish and how fast")
    config_args(d)
    bus_args(d)
    d.add_argument("--seconds", type=seconds, default=2.0, help="how long to listen (default 2)")
    d.add_argument(
        "--acl",
        help="with --zenoh-config: the ACL config (e.g. the hal's) to check "
        "what this identity may publish",
    )
    d.set_defaults(func=cmd_doctor)
