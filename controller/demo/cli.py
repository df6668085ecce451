"""``strata demo [--out DIR] [--seed N] [--budget small|default|paper]``."""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Any

log = logging.getLogger(__name__)


def cmd_demo(args: argparse.Namespace) -> int:
    from controller.demo.pipeline import BUDGETS, run_demo

    level = logging.INFO if args.verbose else logging.WARNING
    logging.basicConfig(
        level=level,
        stream=sys.stderr,
        format="%(asctime)s strata %(levelname)s %(name)s: %(message)s",
    )
    if args.budget not in BUDGETS:  # argparse checks too; a clear error either way
        print(f"strata demo: unknown budget {args.budget!r}", file=sys.stderr)
        return 2
    res = run_demo(
        args.out,
        seed=args.seed,
        budget=args.budget,
        config_file=args.config,
        progress=not args.quiet,
    )
    print(f"report: {res.report}")
    return 0 if res.complete else 1


def register(subparsers: Any) -> None:
    """Add ``demo`` to the ``strata`` sub-commands."""
    from controller.demo.pipeline import BUDGETS

    d = subparsers.add_parser(
        "demo",
        help="the paper's experiment from scratch: explore, build the "
        "hierarchy, run the task, write a report",
    )
    d.add_argument("--out", default="strata-demo", help="output directory (default ./strata-demo)")
    d.add_argument(
        "--seed", type=int, default=0, help="random seed; everything derives from it (default 0)"
    )
    d.add_argument(
        "--budget",
        choices=list(BUDGETS),
        default="default",
        help="robot time per phase: small (~12 min), default (~30 min, <= 10 min wall), "
        "paper (~2 h)",
    )
    d.add_argument("--config", help="a TOML file merged over the default configuration")
    d.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    d.set_defaults(func=cmd_demo)
