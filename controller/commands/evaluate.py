"""``strata evaluate``: success rate and time to target, layered against the baselines
(:mod:`controller.evaluation.evaluate`)."""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Any

from controller.commands._common import (
    config_args,
    count,
    csv,
    load_cfg,
    positive,
    seconds,
    seconds_or_zero,
)
from hal.errors import ConfigError


def cmd_evaluate(args: argparse.Namespace) -> int:
    from controller.evaluation.evaluate import evaluate, write_outputs
    from controller.evaluation.report import table_markdown

    logging.getLogger("controller.learning.layer").setLevel(logging.ERROR)
    cfg = load_cfg(args)
    if args.starts < 1:
        raise ConfigError(f"--starts must be >= 1, got {args.starts}")
    doc = evaluate(
        cfg,
        args.hierarchy,
        starts=args.starts,
        targets=csv(args.targets),
        seed=cfg.seed,
        max_s=args.max_s,
        theta_q=args.theta_q,
        min_distance_m=args.min_distance,
        strategies=csv(args.strategies),
        other_strategies=csv(args.other_strategies),
        workers=args.workers,
        progress=not args.quiet,
        hold_s=args.hold_s,
        fit_missing=args.fit_missing,
    )
    paths = write_outputs(doc, args.out, figures=not args.no_figures)
    print(table_markdown(doc))
    t = doc["timing"]
    print(
        f"{t['episodes']} episodes, {t['sim_ticks']} ticks in {t['wall_s']:.0f} s wall "
        f"({t['sim_ticks'] / max(t['wall_s'], 1e-9):.0f} ticks/s, {t['workers']} worker(s)); "
        f"wrote {', '.join(str(p) for p in paths)}",
        file=sys.stderr,
    )
    return 0


def register(sub: Any) -> None:
    from controller.evaluation.runner import STRATEGIES
    from controller.task import TARGET_POSES

    e = sub.add_parser("evaluate", help="success rate and time to target: layered vs baselines")
    config_args(e)
    e.add_argument("--hierarchy", required=True, help="a hierarchy file (strata demo / train-sim)")
    e.add_argument(
        "--starts", type=count, default=50, help="random far, facing-away starts (default 50)"
    )
    e.add_argument(
        "--targets",
        default=",".join(TARGET_POSES),
        help=f"comma-separated targets: {', '.join(TARGET_POSES)} (default all), or "
        "NAME=D:LAT[:DYAW_DEG], D m in front of the goal and LAT m to its left "
        "(e.g. side=1.5:0.6); front gets --strategies, the others --other-strategies",
    )
    e.add_argument(
        "--strategies",
        default=",".join(STRATEGIES),
        help="strategies on the main target (default layered,bottom,flat)",
    )
    e.add_argument(
        "--other-strategies",
        default="layered",
        help="strategies on the other targets (default layered)",
    )
    e.add_argument("--out", default="evaluation", help="output directory (default ./evaluation)")
    e.add_argument(
        "--max-s", type=seconds, default=60.0, help="robot seconds per episode (default 60)"
    )
    e.add_argument(
        "--hold-s",
        type=seconds_or_zero,
        help="a success is the target reached and held this long, robot s (default: the "
        "config's task.hold_s, 2; 0: one observation, the old test, always shown beside it)",
    )
    e.add_argument(
        "--theta-q", type=float, help="the strategy's theta_Q (default: the hierarchy's)"
    )
    e.add_argument(
        "--fit-missing",
        action="store_true",
        help="fit a bottom module for each target node no module aims at, from the stored "
        "transitions, to finish the approach (learning.strategy.fit_missing; default: the "
        "hierarchy's, off)",
    )
    e.add_argument(
        "--min-distance",
        type=positive,
        default=5.0,
        help="starts at least this far from the goal, m (default 5)",
    )
    e.add_argument(
        "--workers", type=count, default=1, help="worker processes (each its own simulator)"
    )
    e.add_argument("--no-figures", action="store_true", help="JSON and table only")
    e.add_argument("-q", "--quiet", action="store_true", help="no progress")
    e.set_defaults(func=cmd_evaluate)
