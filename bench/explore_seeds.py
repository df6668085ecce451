"""Which random motion gives a working bottom layer whatever the training seed? (issue 12 item 0)

For every exploration variant (``--variant`` = ``[explorer]`` KEY=V,... over the
defaults, or any dotted key such as ``learning.bottom.omni_range=9``; ``""`` the
defaults) and every training seed (``--seeds``), it runs
``--minutes`` of the explorer's random motion in process (``random_frames``: the
explorer peer's ``RandomHold``, the learner's own cut), builds layer 0 by
self-distribution as ``strata demo`` does, and runs bottom-only (and ``flat``, the
flat learner on the same transitions) to ``--target`` from ``--starts`` far,
facing-away starts of ``--eval-seed`` (``strata evaluate``'s starts: the same seed,
the same poses), success = reached and held (``[task] hold_s``). It prints one line
per (variant, seed) as it goes and then a table per variant: episodes held over all
seeds with a Wilson 95 % interval, and how many seeds reached >= 90 %.

    python bench/explore_seeds.py --seeds 101-106 --minutes 12 --starts 12 \\
        --variant "" --variant hold_max_s=6 --variant hold_max_s=6,torques=grid

``--workers 2`` runs two (variant, seed) jobs at once (one per core). ``--cache DIR``
keeps each job's transitions (``DIR/<variant>-<seed>.npz``) and reuses them; a
variant's ``learning.bottom_layer.*`` / ``learning.upper_layer.*`` keys and
``goal_starts``, ``starts`` (how a layer learns, e.g. its discount) leave the motion
and its cut alone, so they are left out of the file's name and such variants share the
defaults' transitions.

``approach=P`` (this bench's own key, not a setting): the random motion, except that
when the goal is far and about straight ahead in the omni image (its top row's three
middle nodes) as the robot enters such a node or a hold ends there, with chance P the
robot drives full forward until the omni node changes (at most 8 s), then the random
holds go on: the straight runs across the aliased far field the random motion almost
never makes (docs/evaluation.md, "Six fresh training seeds"). A biased explorer, to
see whether that data is what the bottom layer lacks.

``goal_starts=skip`` (this bench's own key too): the bottom layer's fit (and the flat
learner's) leaves out, for each module, the transitions that start at the module's goal
(the start's nearest node in the goal's camera is the goal): the goal step is terminal
for the module, so what follows it is no part of its task, yet through the bilinear
weights those transitions make up most of the fitted Q of the goal's neighbours
(``bench/far_node.py --sources``). It wraps ``Layer.fit`` in the worker for that job.

``starts=nearest`` (ours as well): the bottom layer's fit (and the flat learner's) sees
each transition's start as its nearest node per camera, that camera's whole weight on
it, instead of the bilinear blend, so a node's Q comes only from transitions that start
nearest it; the end state (its value) and acting stay blended. Also a ``Layer.fit``
wrapper in the worker.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from controller.config import StrataConfig, learning_config, load_config, parse_overrides
from controller.evaluation.runner import (
    EpisodeRunner,
    Job,
    _FlatPolicy,
    flat_for,
    make_starts,
    target_state,
)
from controller.evaluation.stats import rate_text
from controller.field import load_field
from controller.learning import Hierarchy, LearningConfig
from controller.learning.agents.explore import RandomHold
from controller.learning.contrib import nearest_node
from controller.learning.layer import FitReport, Layer
from controller.learning.transition_store import load_transitions, save_transitions
from controller.learning.transitions import FeatureFrame, Transitions, bottom_transitions
from controller.sim import SimSession, run_episode
from controller.task import Features
from controller.training.simulator import random_frames

BENCH_KEYS = ("approach", "goal_starts", "starts")


def pairs(text: str) -> list[str]:
    """A variant's ``KEY=V`` items: split at the commas outside a TOML list's brackets
    (``learning.bottom.omni_range_px=[90.0,900.0]`` is one item)."""
    out, depth, cur = [], 0, ""
    for ch in text:
        depth += (ch == "[") - (ch == "]")
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    return [kv.strip() for kv in [*out, cur] if kv.strip()]


def bench_key(text: str, name: str, default: str) -> str:
    """The value of this bench's own key ``name`` in a variant (``default`` if absent)."""
    for kv in pairs(text):
        k, _, v = kv.partition("=")
        if k == name:
            return v
    return default


def approach_p(text: str) -> float:
    """The ``approach=P`` of a variant (0: none)."""
    return float(bench_key(text, "approach", "0"))


_FIT = Layer.fit


def start_nearest(tr: Transitions, block: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    """Per transition, the column of its start's largest weight among the nodes of camera
    block ``b`` (``block`` nodes each; bilinear weights: the nearest node), and whether
    the start has any weight there."""
    inb = (tr.s_idx // block == b) & (tr.s_w > 0)
    return np.where(inb, tr.s_w, -1.0).argmax(axis=1), inb.any(axis=1)


def starts_at_goal(tr: Transitions, goals: np.ndarray, block: int) -> np.ndarray:
    """(M, N) bool: transition n starts at goal m (its nearest node in the goal's block)."""
    out = np.zeros((len(goals), len(tr)), dtype=bool)
    rows = np.arange(len(tr))
    for m, g in enumerate(goals.tolist()):
        col, seen = start_nearest(tr, block, g // block)
        out[m] = seen & (tr.s_idx[rows, col] == g)
    return out


def nearest_starts(tr: Transitions, block: int) -> Transitions:
    """``tr`` with each start's weight in a camera block put whole on its nearest node."""
    w = np.zeros_like(tr.s_w)
    rows = np.arange(len(tr))
    for b in np.unique(tr.s_idx[tr.s_w > 0] // block).tolist():
        col, _ = start_nearest(tr, block, b)
        w[rows, col] += np.where((tr.s_idx // block == b), tr.s_w, 0.0).sum(axis=1)
    return dataclasses.replace(tr, s_w=w)


def fit_bench(block: int, skip: bool, nearest: bool) -> Callable[..., FitReport]:
    """``Layer.fit`` for the bottom layer: without each module's transitions from its
    goal (``skip``), from nearest-node starts (``nearest``)."""

    def fit(self: Layer, tr: Transitions, modules: Any = None, *, warm: bool = False) -> FitReport:
        if self.level != 0 or len(tr) == 0 or self.n_modules == 0:
            return _FIT(self, tr, modules, warm=warm)
        if nearest:
            tr = nearest_starts(tr, block)
        if not skip:
            return _FIT(self, tr, modules, warm=warm)
        mods = np.arange(self.n_modules) if modules is None else np.asarray(modules, np.int64)
        keep = ~starts_at_goal(tr, self.goals[mods], block)
        return _FIT(self, tr, modules, warm=warm, keep=keep)

    return fit


def variant_overrides(text: str) -> dict[str, Any]:
    """``"hold_max_s=6,torques=grid"`` -> ``{"explorer": {...}}`` (values as TOML); a
    dotted key is taken whole (``learning.bottom.omni_range=9``); ``BENCH_KEYS`` are this
    bench's own."""
    kvs = [kv for kv in pairs(text) if kv.partition("=")[0] not in BENCH_KEYS]
    items = [kv if "." in kv.partition("=")[0] else f"explorer.{kv}" for kv in kvs]
    return parse_overrides(items) if items else {}


def seeds_of(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


LEARN_ONLY = ("learning.bottom_layer.", "learning.upper_layer.", "goal_starts=", "starts=")


def motion_key(variant: str) -> str:
    """The part of ``variant`` the transitions depend on (``"default"`` if none)."""
    kvs = pairs(variant)
    return ",".join(kv for kv in kvs if not kv.startswith(LEARN_ONLY)) or "default"


def approach_frames(
    sim: SimSession, cfg: StrataConfig, lcfg: LearningConfig, seed: int, n: int, p: float
) -> list[FeatureFrame]:
    """``random_frames``' motion with the straight runs of ``approach=P`` (module doc)."""
    ex = cfg.explorer
    walk = RandomHold(seed, sim.period_s, ex.hold_min_s, ex.hold_max_s, ex.torques)
    rng = np.random.default_rng([seed, 7])
    n_grid = lcfg.bottom.grid_n
    # the omni goal's node on the square grid, whatever grid the state uses (with a
    # range product a run drives on through the range cells of its node)
    far_ahead = {n_grid // 2 + d for d in (-1, 0, 1)}  # the top row's middle
    max_ticks = round(8.0 / sim.period_s)
    run: dict[str, Any] = {"node": None, "until": -1, "last": None, "runs": 0}
    frames: list[FeatureFrame] = []

    def policy(feats: Features, k: int) -> tuple[float, float]:
        views = feats.views()
        uv = feats.omni
        omni = None if uv is None else nearest_node(uv[0], uv[1], n_grid)
        if run["node"] is not None and (omni != run["node"] or k >= run["until"]):
            run["node"] = None
            walk.until_tick = k  # the random holds go on with a new draw
        elif run["node"] is None and omni in far_ahead:
            if (omni != run["last"] or k >= walk.until_tick) and rng.random() < p:
                run.update(node=omni, until=k + max_ticks, runs=run["runs"] + 1)
        run["last"] = omni
        act = (1.0, 1.0) if run["node"] is not None else walk.act(k)
        frames.append(FeatureFrame(views, act, sim.period_s))
        return act

    run_episode(sim, policy, max_ticks=n)
    print(f"  seed {seed}: {run['runs']} straight runs in {n} ticks", flush=True)
    return frames


def job(args: tuple[str, int, argparse.Namespace]) -> dict[str, Any]:
    variant, seed, a = args
    cfg = load_config(a.config, seed=seed, overrides=variant_overrides(variant))
    lcfg = learning_config(cfg, seed)
    t0 = time.monotonic()
    npz = Path(a.cache) / f"{motion_key(variant)}-{seed}.npz" if a.cache else None
    if npz is not None and npz.exists():
        tr = load_transitions(npz)
    else:
        with SimSession(cfg, seed) as sim:
            ticks = round(a.minutes * 60 / sim.period_s)
            p = approach_p(variant)
            if p > 0:
                frames = approach_frames(sim, cfg, lcfg, seed, ticks, p)
            else:
                frames = random_frames(sim, cfg, seed, ticks)
        tr = bottom_transitions(frames, lcfg.bottom)
        if npz is not None:
            npz.parent.mkdir(parents=True, exist_ok=True)
            save_transitions(tr, npz)
    t_data = time.monotonic() - t0
    skip = bench_key(variant, "goal_starts", "keep") == "skip"
    nearest = bench_key(variant, "starts", "blend") == "nearest"
    block = lcfg.bottom.grid_n**2
    Layer.fit = fit_bench(block, skip, nearest) if skip or nearest else _FIT  # type: ignore[method-assign]
    h = Hierarchy(lcfg)
    rep = h.build_layer(0, tr, max_passes=a.max_passes, seed=seed)
    geo = load_field(cfg)
    starts = make_starts(a.starts, a.eval_seed, geo.size, geo.goal_xy)
    out: dict[str, Any] = {
        "variant": variant,
        "seed": seed,
        "transitions": len(tr),
        "modules": rep.n_modules,
        "settled": rep.settled,
    }
    with EpisodeRunner(cfg, h, max_s=a.max_s) as r:
        for s in a.strategies.split(","):
            pol = None
            if s == "flat" and a.flat_goal != "most":
                # the flat learner aimed at the target's node in that camera instead of
                # the node most transitions end at
                ts = target_state(h, r.target(a.target))
                cams = lcfg.bottom.cameras
                size = lcfg.bottom.grid_n**2
                lo = cams.index(a.flat_goal) * size
                goal = next((n for n in ts.at if lo <= n < lo + size), None)
                if goal is not None:
                    pol = _FlatPolicy(h, flat_for(h, ts, tr=tr, goal=goal))
            recs = [r.run(Job(a.target, s, k, p), pol) for k, p in enumerate(starts)]
            out[s] = {
                "held": sum(x.success for x in recs),
                "n": len(recs),
                "times": [round(x.time_s, 1) if x.success else None for x in recs],
                "end_goal_m": [round(x.end_goal_distance_m, 2) for x in recs],
            }
    out["wall_s"] = round(time.monotonic() - t0, 1)
    out["data_wall_s"] = round(t_data, 1)
    line = " ".join(f"{s} {out[s]['held']}/{out[s]['n']}" for s in a.strategies.split(","))
    print(
        f"[{variant or 'default'}] seed {seed}: {len(tr)} transitions, {rep.n_modules} modules"
        f"{'' if rep.settled else ' (not settled)'}: {line} ({out['wall_s']} s wall)",
        flush=True,
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="101-106", help="training seeds: 1,2,5-9")
    ap.add_argument("--variant", action="append", default=None, help="[explorer] KEY=V,...")
    ap.add_argument("--minutes", type=float, default=12.0, help="robot minutes of random motion")
    ap.add_argument("--max-passes", type=int, default=3)
    ap.add_argument("--starts", type=int, default=12)
    ap.add_argument("--eval-seed", type=int, default=907)
    ap.add_argument("--target", default="front")
    ap.add_argument("--strategies", default="bottom,flat")
    ap.add_argument(
        "--flat-goal",
        default="most",
        choices=("most", "wide", "omni"),
        help="the flat learner's goal: the target's node most transitions end at, or its "
        "node in that camera",
    )
    ap.add_argument("--max-s", type=float, default=45.0)
    ap.add_argument("--config", default=None)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--cache", default=None, help="keep/reuse each job's transitions here")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    variants = a.variant if a.variant is not None else [""]
    for v in variants:
        load_config(a.config, overrides=variant_overrides(v))  # a bad key fails here, at once
    jobs = [(v, s, a) for v in variants for s in seeds_of(a.seeds)]
    print(
        f"{len(jobs)} jobs: {len(variants)} variants x {len(seeds_of(a.seeds))} seeds, "
        f"{a.minutes:g} min of motion each, {a.starts} starts of seed {a.eval_seed} to "
        f"{a.target!r}, {a.workers} worker(s)",
        flush=True,
    )
    if a.workers > 1:
        with mp.get_context("spawn").Pool(a.workers) as pool:
            results = list(pool.imap(job, jobs))
    else:
        results = [job(j) for j in jobs]
    print()
    strategies = a.strategies.split(",")
    print(
        "| variant | "
        + " | ".join(f"{s}: held (95 % CI), seeds >= 90 % (95 % CI)" for s in strategies)
        + " |"
    )
    print("|---|" + "---|" * len(strategies))
    for v in variants:
        rs = [x for x in results if x["variant"] == v]
        cells = []
        for s in strategies:
            k = sum(x[s]["held"] for x in rs)
            n = sum(x[s]["n"] for x in rs)
            good = sum(x[s]["held"] >= 0.9 * x[s]["n"] for x in rs)
            per = "/".join(str(x[s]["held"]) for x in rs)
            seeds = rate_text(good, len(rs)).split(" ", 2)[2]
            cells.append(f"{rate_text(k, n)}, {good}/{len(rs)} seeds {seeds}, per seed {per}")
        print(f"| {v or 'default'} | " + " | ".join(cells) + " |")
    print(
        "\nheld: over every episode; the starts of one training seed mostly pass or fail"
        " together, so that interval is too narrow. seeds >= 90 %: over training seeds,"
        " with its Wilson 95 % interval, the unit a claim about the method rests on."
    )
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
