"""``strata evaluate``: success rate and time to target of the layered strategy and its baselines.

From N seeded far, facing-away starts (:func:`controller.task.far_start`), for the
main target ("front", the paper's) the layered strategy, the bottom-layer-only
strategy of the same hierarchy and a flat continuous-Q learner for that target
learned from the same transitions, all from the same starts (``--strategies``); for
the other targets (named, or ``NAME=D:LAT[:DYAW_DEG]`` poses relative to the goal) the
layered strategy with the same hierarchy and no relearning, or any of the three
(``--other-strategies``). Episodes run
in-process on :class:`controller.sim.SimSession` (no bus; the same backend,
vision and command scaling as the peers). Writes ``evaluation.json``,
``evaluation.md`` (the table) and ``eval_*.png`` into ``--out``.

"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

from controller.config import StrataConfig
from controller.evaluation.report import table_markdown, unvisited_line, write_figures, write_json
from controller.evaluation.runner import (
    STRATEGIES,
    Job,
    make_starts,
    run_jobs,
    summarize,
)
from controller.field import load_field
from controller.progress import Progress
from controller.task import DEFAULT_TOL, TARGET_POSES, target_label, target_offsets, target_pose
from hal.errors import ConfigError

log = logging.getLogger(__name__)

MAIN_TARGET = "front"
#: a target pose keeps this far from the walls (the robot's half-width and some)
TARGET_MARGIN_M = 0.3
FORMAT = "strata-evaluation"
VERSION = 2  # 2: success is reached and held; the one-tick test beside it


def evaluate(
    cfg: StrataConfig,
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
    hold_s: float | None = None,
    fit_missing: bool = False,
) -> dict[str, Any]:
    """Run the evaluation and return the ``evaluation.json`` document.

    ``targets``: names or ``NAME=D:LAT[:DYAW_DEG]`` specs (:func:`controller.task.target_offsets`).
    ``strategies`` (default all of layered, bottom, flat) run on the main target
    ("front"), ``other_strategies`` (default layered only: the same hierarchy, no
    relearning) on the others. ``hold_s``: a success is the target reached and held
    this long (robot s; None: the config's ``task.hold_s``; 0: the one-tick test; the
    one-tick figure is reported beside it either way). The same ``seed`` gives the same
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
    geo = load_field(cfg)  # the world config alone: no simulator started for it
    field_lw, goal_xy = geo.size, geo.goal_xy
    for t in targets:
        x, y, _ = target_pose(t, goal_xy)
        if abs(x) > field_lw[0] / 2 - TARGET_MARGIN_M or abs(y) > field_lw[1] / 2 - TARGET_MARGIN_M:
            raise ConfigError(
                f"target {t!r} at ({x:.2f}, {y:.2f}) m is not inside the "
                f"{field_lw[0]:g} x {field_lw[1]:g} m field (kept {TARGET_MARGIN_M} m from the walls)"
            )
    hold_s = cfg.task.hold_s if hold_s is None else float(hold_s)
    if not 0.0 <= hold_s < max_s:
        raise ConfigError(f"--hold-s must be in [0, --max-s {max_s:g}) s, got {hold_s!r}")
    pts = make_starts(starts, seed, field_lw, goal_xy, min_distance_m)
    plan: list[tuple[str, str]] = []
    for t in targets:
        for s in strategies if t == MAIN_TARGET else other_strategies:
            plan.append((t, s))
    jobs = [Job(t, s, k, p) for t, s in plan for k, p in enumerate(pts)]
    from controller.sim import SimSession

    with SimSession(cfg) as sim:
        tg = {t: sim.record_target(t).to_dict() for t in targets}
    nodes = {t: target_nodes(h, tg[t]) for t in targets}
    for t in targets:
        line = unvisited_line(t, nodes[t])
        if line:
            log.warning("%s", line)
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
        hold_s=hold_s,
        fit_missing=fit_missing,
    )
    bar.close()
    wall = time.monotonic() - t0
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
            "hold_s": hold_s,
            "hold": cfg.task.hold,
            "fit_missing": fit_missing or h.cfg.strategy.fit_missing,
            "main_target": MAIN_TARGET,
            "targets": targets,
            "strategies": strategies,
            "other_strategies": other_strategies,
            "backend": "in-process SimSession (sim backend, same vision and command scaling "
            "as the peers, no bus)",
            "period_s": cfg.hal.period_s,
        },
        "world": {
            "field_m": list(field_lw),
            "goal_xy": list(goal_xy),
            "goal_width_m": geo.goal_width_m,
        },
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
    from controller.learning.contrib import node_steps
    from controller.task import Target

    ts = target_state(h, Target.from_dict(target))
    data = h.data[0] if h.data else Transitions.empty()
    counts = FlatQ.goal_counts(ts, data).tolist()
    cand = TaskStrategy(h, ts).candidates
    visits = data.visits()
    seen = visits.get(tuple(ts.at), 0)
    out: dict[str, Any] = {
        "nodes": list(ts.at),
        "transitions_ending_at": dict(zip([str(n) for n in ts.at], counts, strict=True)),
        # the pair itself (both cameras' nodes together): what "visited" means
        "visited_transitions": seen,
        "candidate_goals": [int(h.layers[lv].goals[c]) for lv, c in enumerate(cand)],
        "flat_goal": FlatQ.best_goal(ts, data, h.n_bottom_goal_states) if len(data) else None,
    }
    if not seen:
        b = h.cfg.bottom
        near = [
            (node_steps(ts.at, at, b.cameras, b.grid_n, b.polar(), b.area()), -k, at)
            for at, k in visits.items()
        ]
        near = [x for x in near if x[0] < float("inf")]
        if near:
            d, k, at = min(near)
            out["nearest_visited"] = {"nodes": list(at), "transitions": -k, "steps": round(d, 2)}
    return out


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
