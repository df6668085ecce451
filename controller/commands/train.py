"""``strata train``: a hierarchy from recorded explorations, pooled
(:mod:`controller.training.from_log`); ``strata train-sim``: a whole hierarchy learned
in-process on the simulator (:mod:`controller.training.simulator`)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

from controller.commands._common import config_args, count, load_cfg, minutes, minutes_or_zero, seed


def cmd_train(args: argparse.Namespace) -> int:
    from controller.training.from_log import train_from_logs

    def say(msg: str) -> None:
        print(f"strata train: {msg}", file=sys.stderr, flush=True)

    res = train_from_logs(
        list(args.log), args.out, seed=args.seed, max_passes=args.max_passes, say=say
    )
    print(
        f"{res['frames']} frames of {res['ticks']} ticks -> {res['transitions']} SMDP transitions; "
        f"bottom layer: {res['modules']} modules ({'settled' if res['settled'] else 'not settled'} "
        f"after {res['passes']} passes; {res['events']}); seed {res['seed']}",
        file=sys.stderr,
    )
    for row in res["layers"][1:]:
        print(
            f"layer {row['level']}: {row['modules']} modules from {row['transitions']} transitions "
            f"of {row['logs']} logs ({'settled' if row['settled'] else 'not settled'} after "
            f"{row['passes']} passes; {row['events']})",
            file=sys.stderr,
        )
    print(f"hierarchy: {res['out']}")
    return 0


def cmd_train_sim(args: argparse.Namespace) -> int:
    from controller.config import merge_config, parse_overrides
    from controller.learning import LearningConfig, save
    from controller.training.simulator import train_sim

    logging.getLogger("controller.learning.layer").setLevel(logging.ERROR)
    cfg = load_cfg(args)
    if args.set:  # keys of the [learning] table, typed and checked: one line if bad
        cfg = merge_config(cfg, {"learning": parse_overrides(args.set, LearningConfig)})
    h, rep = train_sim(
        cfg,
        bottom_minutes=args.minutes,
        upper_minutes=args.upper_minutes,
        seed=cfg.seed,
        lcfg=cfg.learning,
        max_layers=args.max_layers,
        max_passes=args.max_passes,
        progress=not args.quiet,
        refine_minutes=[args.refine_minutes] if args.refine_minutes > 0 else [],
    )
    out = save(h, args.out)
    Path(str(out) + ".report.json").write_text(json.dumps(rep.to_dict(), indent=1))
    for lr in rep.layers:
        print(
            f"layer {lr.level}: {lr.modules} modules from {lr.transitions} transitions "
            f"({lr.explore_s / 60:.1f} min of motion; settled {lr.settled} after {lr.passes} passes"
            + (f"; steps {lr.outcomes}" if lr.outcomes else "")
            + ")"
        )
    print(f"wrote {out} in {rep.wall_s:.0f} s wall")
    return 0


def register(sub: Any) -> None:
    t = sub.add_parser(
        "train", help="learn a hierarchy offline from recorded exploration logs (pooled)"
    )
    t.add_argument(
        "--log",
        required=True,
        nargs="+",
        metavar="FILE.mcap",
        help="exploration logs (strata run / demo), any number: random exploration for layer 0 "
        "pooled, upper-layer explorations for the layers above",
    )
    t.add_argument(
        "-o", "--out", required=True, metavar="HIERARCHY", help="the hierarchy file to write"
    )
    t.add_argument("--seed", type=seed, help="learning seed (default: the run's)")
    t.add_argument(
        "--max-passes", type=count, default=5, help="self-distribution passes (default 5)"
    )
    t.set_defaults(func=cmd_train)

    s = sub.add_parser("train-sim", help="learn a hierarchy in-process on the simulator (no bus)")
    config_args(s)
    s.add_argument(
        "--minutes",
        type=minutes,
        default=30.0,
        help="robot minutes of random motion for the bottom layer (default 30)",
    )
    s.add_argument(
        "--upper-minutes",
        type=minutes_or_zero,
        default=15.0,
        help="robot minutes of exploration per upper layer (default 15; 0: bottom only)",
    )
    s.add_argument(
        "--refine-minutes",
        type=minutes_or_zero,
        default=0.0,
        help="robot minutes of directed exploration of the built bottom layer, then layer 0 "
        "rebuilt (strata demo's refine0 phase; default 0: none)",
    )
    s.add_argument("--max-layers", type=count, help="stop after this many layers")
    s.add_argument(
        "--max-passes", type=count, default=3, help="self-distribution passes per layer (default 3)"
    )
    s.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="a learning setting, e.g. bottom_layer.gamma=0.6 (repeatable)",
    )
    s.add_argument("-o", "--out", required=True, help="the hierarchy file to write (.npz)")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress")
    s.set_defaults(func=cmd_train_sim)
