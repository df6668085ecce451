"""``strata sweep``: a grid of trainings and episodes, in this process or on Dask
(:mod:`controller.sweep`, ``docs/sweeps.md``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hal.errors import ConfigError


def cmd_sweep(args: argparse.Namespace) -> int:
    from controller.sweep import engine, report
    from controller.sweep.config import load_sweep
    from controller.sweep.tasks import code_version

    if args.workers < 0:
        raise ConfigError(f"--workers must be >= 0, got {args.workers}")
    sc, base = load_sweep(args.config)
    plan = engine.build_plan(sc, base)
    out = Path(args.out or Path("sweeps-out") / sc.sweep.name)
    cache = engine.Cache(Path(args.cache) if args.cache else out / "cache")
    if args.dry_run:
        print(dry_run_text(plan, cache, args.workers or 1))
        return 0
    client = cluster = None
    where = "this process"
    try:
        if args.scheduler or args.workers > 0:
            client, cluster = engine.connect(args.scheduler, args.workers, args.timeout)
            n = len(client.scheduler_info()["workers"])
            where = f"{args.scheduler or 'a LocalCluster'} ({n} workers)"
        print(f"strata sweep: {sc.sweep.name} on {where}, cache {cache.root}", file=sys.stderr)
        trains, eps, st = engine.run_plan(plan, cache, client=client, progress=not args.quiet)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    timing = {**st.__dict__, "where": where}
    doc = report.build_doc(sc, plan, trains, eps, timing, code_version())
    paths = report.write(doc, out, with_figures=not args.no_figures)
    print(report.markdown(doc))
    print(f"wrote {', '.join(str(p) for p in paths)}", file=sys.stderr)
    return 0


def dry_run_text(plan: Any, cache: Any, workers: int) -> str:
    from controller.sweep.engine import EPISODE_S_PER_TICK, TRAIN_S_PER_TICK

    tr = list(plan.trainings)
    t_left = [k for k in tr if not cache.has_train(k)]
    e_left = [e for e in plan.episodes if not cache.has_episode(e.key())]
    t_cost = sum(plan.train_cost_s(k) for k in t_left)
    e_cost = sum(plan.episode_cost_s(e) for e in e_left)
    longest = max((plan.train_cost_s(k) for k in t_left), default=0.0)
    wall = max(longest, (t_cost + e_cost) / max(workers, 1))
    lines = ["plan:"]
    for k in tr:
        m = plan.train_meta[k]
        spec = plan.trainings[k]
        lines.append(
            f"  train seed {m['seed']} budget {m['budget']} {list(spec.explore_s)} s "
            f"settings {m['settings']}: {'cached' if k not in t_left else f'~{plan.train_cost_s(k):.0f} s'}"
        )
    n_ep = len(plan.episodes)
    lines += [
        f"  episodes: {n_ep} ({len(tr)} trainings x {n_ep // max(len(tr), 1)} "
        f"target/strategy/start), {n_ep - len(e_left)} cached",
        f"to do: {len(t_left)} trainings (~{t_cost / 60:.1f} CPU min) and {len(e_left)} episodes "
        f"(~{e_cost / 60:.1f} CPU min); ~{wall / 60:.1f} min wall on {workers} worker(s) "
        f"(at {TRAIN_S_PER_TICK * 1000:.1f} ms per training tick, "
        f"{EPISODE_S_PER_TICK * 1000:.1f} ms per episode tick, measured: docs/sweeps.md)",
    ]
    return "\n".join(lines)


def register(sub: Any) -> None:
    s = sub.add_parser(
        "sweep", help="a grid of trainings and episodes (seeds, budgets, settings), on Dask"
    )
    s.add_argument("--config", required=True, metavar="FILE.toml", help="the sweep (sweeps/*.toml)")
    s.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="a running Dask scheduler, tcp://HOST:8786 (default: --workers local processes)",
    )
    s.add_argument(
        "--workers",
        type=int,
        default=2,
        help="local worker processes when no --scheduler (default 2; 0: in this process)",
    )
    s.add_argument(
        "--timeout", type=float, default=10.0, help="seconds to reach the scheduler (default 10)"
    )
    s.add_argument("--out", metavar="DIR", help="output directory (default sweeps-out/NAME)")
    s.add_argument("--cache", metavar="DIR", help="the task cache (default OUT/cache)")
    s.add_argument("--dry-run", action="store_true", help="print the plan and its cost only")
    s.add_argument("--no-figures", action="store_true", help="JSON and tables only")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress")
    s.set_defaults(func=cmd_sweep)
