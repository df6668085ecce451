"""``strata demo [--out DIR] [--seed N] [--budget small|default|paper]``: the paper's
experiment from scratch (:mod:`controller.demo`)."""

from __future__ import annotations

import argparse
from typing import Any

from controller.commands._common import seconds_or_zero, seed


def cmd_demo(args: argparse.Namespace) -> int:
    import dataclasses

    from controller.demo.pipeline import BUDGETS, run_demo

    budget = BUDGETS[args.budget]
    if args.refine_s:
        budget = dataclasses.replace(budget, refine_s=list(args.refine_s))
    res = run_demo(
        args.out,
        seed=args.seed,
        budget=budget,
        config_file=args.config,
        progress=not args.quiet,
        robots=args.robots,
    )
    print(f"report: {res.report}")
    return 0 if res.complete else 1


def register(sub: Any) -> None:
    from controller.demo.pipeline import BUDGETS

    d = sub.add_parser(
        "demo",
        help="the paper's experiment from scratch: explore, build the "
        "hierarchy, run the task, write a report",
    )
    d.add_argument("--out", default="strata-demo", help="output directory (default ./strata-demo)")
    d.add_argument(
        "--seed", type=seed, default=0, help="random seed; everything derives from it (default 0)"
    )
    d.add_argument(
        "--budget",
        choices=list(BUDGETS),
        default="default",
        help="robot time per phase (default: default; its wall time <= 10 min on 2 cores): "
        + "; ".join(f"{name}: {b.plan()}" for name, b in BUDGETS.items()),
    )
    d.add_argument(
        "--refine-s",
        type=seconds_or_zero,
        nargs="+",
        metavar="S",
        help="after layer 0 is built, a directed pass of S robot s each (its modules at random, "
        "then layer 0 rebuilt: docs/evaluation.md 'Every seed'); default none",
    )
    d.add_argument("--config", help="a TOML file merged over the default configuration")
    d.add_argument(
        "--robots",
        type=int,
        default=1,
        metavar="N",
        help="simulated robots sharing each exploration phase's robot time, their experience "
        "pooled by one learner (default 1; at most 2 per usable core; docs/multi-robot.md)",
    )
    d.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    d.set_defaults(func=cmd_demo)
