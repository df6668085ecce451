"""``strata evaluate``: success rate and time to target of the layered strategy and its baselines.

From N seeded far, facing-away starts (:func:`controller.task.far_start`), for the
main target ("front", the paper's) the layered strategy, the bottom-layer-only
strategy of the same hierarchy and a flat continuous-Q learner for that target
learned from the same transitions, all from the same starts (``--strategies``); for
the other targets (named, or ``NAME=D:LAT[:DYAW_DEG]`` poses relative to the goal) the
layered strategy with the same hierarchy and no relearning, or any of the three
(``--other-strategies``). Episodes run
in-process on :class:`controller.simsession.SimSession` (no bus; the same backend,
vision and command scaling as the peers). Writes ``evaluation.json``,
``evaluation.md`` (the table) and ``eval_*.png`` into ``--out``.

Also ``strata train-sim``: learn a hierarchy in-process on the simulator
(:mod:`controller.evaluation.train`), the same kind of file ``strata demo`` writes.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

from controller.evaluation.report import table_markdown, write_figures, write_json
from controller.evaluation.runner import (
    STRATEGIES,
    Job,
    make_starts,
    run_jobs,
    summarize,
    world_geometry,
)
from controller.progress import Progress
from controller.task import DEFAULT_TOL, TARGET_POSES, target_label, target_offsets, target_pose
from hal.errors import ConfigError

log = logging.getLogger(__name__)

MAIN_TARGET = "front"
#: a target pose keeps this far from the walls (the robot's half-width and some)
TARGET_MARGIN_M = 0.3
FORMAT = "strata-evaluation"
VERSION = 1


def evaluate(
    cfg: dict[str, Any],
    hierarchy: str | Path,
    *,
    starts: int = 50,
    targets: list[str] | None = None,
    seed: int = 0,
    max_s: float = 60.0,
    theta_q: float | None = None,
    min_distance_m: float = 5.0,
    strategies: list[str] | None = None,
    other_strategies: list[str] | None = None,
    workers: int = 1,
    tol: float = DEFAULT_TOL,
    progress: bool = False,
) -> dict[str, Any]:
    """Run the evaluation and return the ``evaluation.json`` document.

    ``targets``: names or ``NAME=D:LAT[:DYAW_DEG]`` specs (:func:`controller.task.target_offsets`).
    ``strategies`` (default all of layered, bottom, flat) run on the main target
    ("front"), ``other_strategies`` (default layered only: the same hierarchy, no
    relearning) on the others. The same ``seed`` gives the same
    starts and, the episodes being deterministic, the same document (but ``wall_s``).
    """
    from controller.learning import load

    targets = list(targets or list(TARGET_POSES))
    for t in targets:
        target_offsets(t)  # a clear error on an unknown name or a bad spec
    labels = [target_label(t) for t in targets]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"a target name is used twice in {', '.join(targets)}")
    strategies = list(strategies or STRATEGIES)
    other_strategies = list(other_strategies or ["layered"])
    for flag, group in (("--strategies", strategies), ("--other-strategies", other_strategies)):
        for s in group:
            if s not in STRATEGIES:
                raise ConfigError(f"{flag}: unknown strategy {s!r}; known: {', '.join(STRATEGIES)}")
    if MAIN_TARGET not in targets and strategies != list(STRATEGIES):
        log.warning(
            "--strategies applies to the main target %r, which is not evaluated", MAIN_TARGET
        )
    if max_s <= 0:
        raise ConfigError(f"--max-s must be > 0 s, got {max_s!r}")
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers!r}")
    h = load(hierarchy)  # fail early with a clear message on a bad file
    if theta_q is not None and not 0.0 <= theta_q <= 1.0:
        raise ConfigError(f"theta_Q must be in [0, 1], got {theta_q!r}")
    field_lw, goal_xy = world_geometry(cfg)
    for t in targets:
        x, y, _ = target_pose(t, goal_xy)
        if abs(x) > field_lw[0] / 2 - TARGET_MARGIN_M or abs(y) > field_lw[1] / 2 - TARGET_MARGIN_M:
            raise ConfigError(
                f"target {t!r} at ({x:.2f}, {y:.2f}) m is not inside the "
                f"{field_lw[0]:g} x {field_lw[1]:g} m field (kept {TARGET_MARGIN_M} m from the walls)"
            )
    pts = make_starts(starts, seed, field_lw, goal_xy, min_distance_m)
    plan: list[tuple[str, str]] = []
    for t in targets:
        for s in strategies if t == MAIN_TARGET else other_strategies:
            plan.append((t, s))
    jobs = [Job(t, s, k, p) for t, s in plan for k, p in enumerate(pts)]
    bar = Progress(len(jobs), "episodes", label="evaluate ", enabled=progress)
    t0 = time.monotonic()
    recs = run_jobs(
        cfg,
        hierarchy,
        jobs,
        max_s=max_s,
        theta_q=theta_q,
        tol=tol,
        workers=workers,
        on_done=bar.update,
    )
    bar.close()
    wall = time.monotonic() - t0
    from controller.simsession import SimSession

    with SimSession(cfg) as sim:
        tg = {t: sim.record_target(t).to_dict() for t in targets}
        goal_w = float(sim.world.cfg["goal"]["width_m"])
    nodes = {t: target_nodes(h, tg[t]) for t in targets}
    runs = []
    for t, s in plan:
        group = [r for r in recs if r.target == t and r.strategy == s]
        runs.append(
            {
                "target": t,
                "strategy": s,
                **summarize(group),
                "results": [r.to_dict() for r in group],
            }
        )
    sim_ticks = sum(r.ticks for r in recs)
    return {
        "format": FORMAT,
        "version": VERSION,
        "hierarchy": {
            "path": str(hierarchy),
            "module_counts": [L.n_modules for L in h.layers],
            "bottom_transitions": len(h.data[0]) if h.data else 0,
        },
        "settings": {
            "starts": starts,
            "seed": seed,
            "max_s": max_s,
            "min_distance_m": min_distance_m,
            "theta_q": h.cfg.strategy.theta_q if theta_q is None else theta_q,
            "tol": tol,
            "main_target": MAIN_TARGET,
            "targets": targets,
            "strategies": strategies,
            "other_strategies": other_strategies,
            "backend": "in-process SimSession (sim backend, same vision and command scaling "
            "as the peers, no bus)",
            "period_s": cfg["hal"]["period_s"],
        },
        "world": {"field_m": list(field_lw), "goal_xy": list(goal_xy), "goal_width_m": goal_w},
        "targets": tg,
        "target_nodes": nodes,
        "starts_poses": [list(p) for p in pts],
        "runs": runs,
        "timing": {
            "episodes": len(recs),
            "sim_ticks": sim_ticks,
            "wall_s": wall,
            "workers": workers,
        },
    }


def target_nodes(h: Any, target: dict[str, Any]) -> dict[str, Any]:
    """Where a target lies for the learner: its state's nearest nodes (one per camera
    seeing the goal), how many bottom transitions end at each, the goal of each layer's
    candidate (layer 0: a bottom node; layer k: the index of a layer k-1 module), and the
    flat learner's goal node."""
    from controller.evaluation.runner import target_state
    from controller.learning import FlatQ, TaskStrategy, Transitions
    from controller.task import Target

    ts = target_state(h, Target.from_dict(target))
    data = h.data[0] if h.data else Transitions.empty()
    counts = FlatQ.goal_counts(ts, data).tolist()
    cand = TaskStrategy(h, ts).candidates
    return {
        "nodes": list(ts.at),
        "transitions_ending_at": dict(zip([str(n) for n in ts.at], counts, strict=True)),
        "candidate_goals": [int(h.layers[lv].goals[c]) for lv, c in enumerate(cand)],
        "flat_goal": FlatQ.best_goal(ts, data) if len(data) else None,
    }


def write_outputs(doc: dict[str, Any], out: str | Path, figures: bool = True) -> list[Path]:
    """evaluation.json, evaluation.md and (``figures``) the PNGs into ``out``."""
    d = Path(out)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create the output directory {d}: {exc}") from None
    paths = [write_json(doc, d)]
    md = d / "evaluation.md"
    md.write_text("# Evaluation\n\n" + table_markdown(doc))
    paths.append(md)
    if figures:
        paths += write_figures(doc, d)
    return paths


# -- command line ------------------------------------------------------------------------
def _csv(s: str) -> list[str]:
    return [x.strip() for x in s.split(",") if x.strip()]


def cmd_evaluate(args: argparse.Namespace) -> int:
    from controller.cli import _load_cfg, _setup_logging

    _setup_logging(args.verbose)
    logging.getLogger("controller.learning.layer").setLevel(logging.ERROR)
    cfg = _load_cfg(args)
    if args.starts < 1:
        raise ConfigError(f"--starts must be >= 1, got {args.starts}")
    doc = evaluate(
        cfg,
        args.hierarchy,
        starts=args.starts,
        targets=_csv(args.targets),
        seed=cfg["seed"],
        max_s=args.max_s,
        theta_q=args.theta_q,
        min_distance_m=args.min_distance,
        strategies=_csv(args.strategies),
        other_strategies=_csv(args.other_strategies),
        workers=args.workers,
        progress=not args.quiet,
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


def cmd_train_sim(args: argparse.Namespace) -> int:
    from controller.cli import _load_cfg, _setup_logging
    from controller.config import learning_config
    from controller.evaluation.train import train_sim
    from controller.learning import LearningConfig, save

    _setup_logging(args.verbose)
    logging.getLogger("controller.learning.layer").setLevel(logging.ERROR)
    cfg = _load_cfg(args)
    lc = learning_config(cfg)
    if args.set:
        d = lc.to_dict()
        for item in args.set:
            key, sep, val = item.partition("=")
            if not sep:
                raise ConfigError(
                    f"--set wants KEY=VALUE (e.g. bottom_layer.gamma=0.6), got {item!r}"
                )
            node = d
            *parents, leaf = key.split(".")
            for k in parents:
                if not isinstance(node.get(k), dict):
                    raise ConfigError(f"--set: unknown learning setting {key!r}")
                node = node[k]
            try:
                node[leaf] = json.loads(val)
            except ValueError:
                node[leaf] = val
        lc = LearningConfig.from_dict(d)
    h, rep = train_sim(
        cfg,
        bottom_minutes=args.minutes,
        upper_minutes=args.upper_minutes,
        seed=cfg["seed"],
        lcfg=lc,
        max_layers=args.max_layers,
        max_passes=args.max_passes,
        progress=not args.quiet,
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


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``strata evaluate`` and ``strata train-sim`` to the CLI."""
    from controller.cli import _config_args

    e = sub.add_parser("evaluate", help="success rate and time to target: layered vs baselines")
    _config_args(e)
    e.add_argument("--hierarchy", required=True, help="a hierarchy file (strata demo / train-sim)")
    e.add_argument(
        "--starts", type=int, default=50, help="random far, facing-away starts (default 50)"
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
        "--max-s", type=float, default=60.0, help="robot seconds per episode (default 60)"
    )
    e.add_argument(
        "--theta-q", type=float, help="the strategy's theta_Q (default: the hierarchy's)"
    )
    e.add_argument(
        "--min-distance",
        type=float,
        default=5.0,
        help="starts at least this far from the goal, m (default 5)",
    )
    e.add_argument(
        "--workers", type=int, default=1, help="worker processes (each its own simulator)"
    )
    e.add_argument("--no-figures", action="store_true", help="JSON and table only")
    e.add_argument("-q", "--quiet", action="store_true", help="no progress")
    e.set_defaults(func=cmd_evaluate)

    t = sub.add_parser("train-sim", help="learn a hierarchy in-process on the simulator (no bus)")
    _config_args(t)
    t.add_argument(
        "--minutes",
        type=float,
        default=30.0,
        help="robot minutes of random motion for the bottom layer (default 30)",
    )
    t.add_argument(
        "--upper-minutes",
        type=float,
        default=15.0,
        help="robot minutes of exploration per upper layer (default 15; 0: bottom only)",
    )
    t.add_argument("--max-layers", type=int, help="stop after this many layers")
    t.add_argument(
        "--max-passes", type=int, default=3, help="self-distribution passes per layer (default 3)"
    )
    t.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="a learning setting, e.g. bottom_layer.gamma=0.6 (repeatable)",
    )
    t.add_argument("-o", "--out", required=True, help="the hierarchy file to write (.npz)")
    t.add_argument("-q", "--quiet", action="store_true", help="no progress")
    t.set_defaults(func=cmd_train_sim)
