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
variant's ``learning.bottom_layer.*`` / ``learning.upper_layer.*`` keys (how a layer
learns, e.g. its discount) leave the motion and its cut alone, so they are left out of
the file's name and such variants share the defaults' transitions.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import learning_config, load_config, parse_overrides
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
from controller.learning import Hierarchy
from controller.learning.transition_store import load_transitions, save_transitions
from controller.learning.transitions import bottom_transitions
from controller.sim import SimSession
from controller.training.simulator import random_frames


def variant_overrides(text: str) -> dict[str, Any]:
    """``"hold_max_s=6,torques=grid"`` -> ``{"explorer": {...}}`` (values as TOML); a
    dotted key is taken whole (``learning.bottom.omni_range=9``)."""
    kvs = [kv.strip() for kv in text.split(",") if kv.strip()]
    items = [kv if "." in kv.partition("=")[0] else f"explorer.{kv}" for kv in kvs]
    return parse_overrides(items) if items else {}


def seeds_of(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


LEARN_ONLY = ("learning.bottom_layer.", "learning.upper_layer.")


def motion_key(variant: str) -> str:
    """The part of ``variant`` the transitions depend on (``"default"`` if none)."""
    kvs = [kv.strip() for kv in variant.split(",") if kv.strip()]
    return ",".join(kv for kv in kvs if not kv.startswith(LEARN_ONLY)) or "default"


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
            frames = random_frames(sim, cfg, seed, round(a.minutes * 60 / sim.period_s))
        tr = bottom_transitions(frames, lcfg.bottom)
        if npz is not None:
            npz.parent.mkdir(parents=True, exist_ok=True)
            save_transitions(tr, npz)
    t_data = time.monotonic() - t0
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
        + " | ".join(f"{s}: held (95 % CI), seeds >= 90 %" for s in strategies)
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
            cells.append(f"{rate_text(k, n)}, {good}/{len(rs)} seeds ({per})")
        print(f"| {v or 'default'} | " + " | ".join(cells) + " |")
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
