"""Does a pass of directed exploration after the random one fix a seed's bottom layer? (issue 12)

A measurement for docs/evaluation.md ("A directed pass over the bottom layer"). From a
hierarchy's bottom layer (a demo's ``hierarchy.npz``: its transitions and layer 0; or
``--minutes`` of in-process random motion, built here), it gathers ``--extra`` minutes
of more experience of one ``--kind`` from the world's start:

- ``random``: more of the explorer's uniform random torques (the control: as much
  more motion, not directed);
- ``directed``: :class:`~controller.learning.agents.BottomRefiner` (``strata demo
  --refine-s``'s pass): random settled bottom modules run, each hold one representative
  action by Q plus ``--bonus`` / sqrt(1 + tries from that node), held 0.3-6 s;
- ``none``: the stored data alone;

(``--extra-npz F``: saved there, or loaded if it exists; ``A.npz,B.npz``: those pooled),
then refits the flat module for ``--target`` (with ``--rebuild`` the bottom layer too,
by self-distribution, and runs bottom-only as well) on the old and the new transitions
together, prints the far straight-ahead node's figures (the flat module's Q there, full
forward's margin over the best other action, the transitions from there, with forward,
and those ending at the goal) and runs it from ``strata evaluate``'s seeded far,
facing-away starts (the same ``--seed``, ``--max-s``: the same starts; ``--starts 0``:
the figures alone).

    python bench/refine.py --hierarchy S23/hierarchy.npz --kind directed --bonus 0.1 \
        --extra 6 --rebuild --extra-npz D6.npz --starts 12 --seed 7 --max-s 45
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import learning_config, load_config
from controller.evaluation.runner import (
    EpisodeRunner,
    Job,
    _FlatPolicy,
    _StrategyPolicy,
    flat_for,
    make_starts,
    summarize,
    target_state,
)
from controller.field import load_field
from controller.learning import Hierarchy, load
from controller.learning.agents import BottomRefiner
from controller.learning.contrib import REP_TORQUES
from controller.learning.transition_store import load_transitions, save_transitions
from controller.learning.transitions import FeatureFrame, bottom_transitions
from controller.sim import SimSession, run_episode
from controller.training.simulator import random_frames

BONUS = [0.1]
FORWARD = int(np.flatnonzero((REP_TORQUES == 1.0).all(axis=1))[0])


def extra_frames(
    cfg: Any, h: Hierarchy, kind: str, minutes: float, seed: int
) -> list[FeatureFrame]:
    """``minutes`` of experience of ``kind`` from the world's start, as bottom frames."""
    with SimSession(cfg, seed) as sim:
        n = round(minutes * 60.0 / sim.period_s)
        if kind == "random":
            return random_frames(sim, cfg, seed, n)
        agent = BottomRefiner(h, h.cfg.bottom, sim.period_s, seed, bonus=BONUS[0])

        def policy(feats: Any, k: int) -> tuple[float, float]:
            st = agent.act(k, feats.views())
            return st.left, st.right

        run_episode(sim, policy, max_ticks=n)
        return agent.frames


def far_node(h: Hierarchy, flat: Any, tr: Any) -> dict[str, Any]:
    """At the flat module's far straight-ahead node (the top row of its goal's omni
    column: the goal 3.3-9 m ahead): its Q per action, full forward's margin over the
    best other action, and the transitions that start there (nearest node), with full
    forward as their main action, and of those the ones that end at the goal."""
    n = h.cfg.bottom.grid_n
    omni0 = h.cfg.bottom.cameras.index("omni") * n * n
    if flat.goal < omni0:
        return {"node": None}
    far = omni0 + (flat.goal - omni0) % n
    q = flat.layer.Q[0, far]
    rows = np.arange(len(tr))
    start = tr.s_idx[rows, tr.s_w.argmax(axis=1)] == far
    fwd = start & (tr.a_idx[rows, tr.a_w.argmax(axis=1)] == FORWARD)
    hit = tr.reached(np.array([flat.goal]))[:, 0]
    return {
        "node": int(far),
        "q": [round(float(x), 3) for x in q],
        "forward_margin": round(float(q[FORWARD] - np.delete(q, FORWARD).max()), 3),
        "from_far": int(start.sum()),
        "forward": int(fwd.sum()),
        "forward_to_goal": int((fwd & hit).sum()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hierarchy")
    ap.add_argument("--minutes", type=float, default=0.0, help="in-process random base instead")
    ap.add_argument("--base-seed", type=int, default=0)
    ap.add_argument("--kind", choices=("none", "random", "directed"), default="directed")
    ap.add_argument("--extra", type=float, default=4.0, help="minutes of extra experience")
    ap.add_argument("--extra-seed", type=int, default=99)
    ap.add_argument("--rebuild", action="store_true", help="rebuild layer 0, run bottom-only too")
    ap.add_argument("--max-passes", type=int, default=3)
    ap.add_argument("--starts", type=int, default=12, help="0: the far node's figures only")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--max-s", type=float, default=45.0)
    ap.add_argument("--target", default="front")
    ap.add_argument("--json")
    ap.add_argument(
        "--extra-npz",
        help="save the extra transitions here (or load them if it exists; A.npz,B.npz,...: "
        "load those, pooled)",
    )
    ap.add_argument("--bonus", type=float, default=0.1, help="directed: the count bonus")
    a = ap.parse_args(argv)
    BONUS[0] = a.bonus
    cfg = load_config()
    t0 = time.monotonic()
    if a.hierarchy:
        h = load(a.hierarchy)
        del h.layers[1:], h.data[1:]
    else:
        lcfg = learning_config(cfg, a.base_seed)
        h = Hierarchy(lcfg)
        with SimSession(cfg, a.base_seed) as sim:
            fr = random_frames(sim, cfg, a.base_seed, round(a.minutes * 60 / sim.period_s))
        h.build_layer(
            0, bottom_transitions(fr, lcfg.bottom), max_passes=a.max_passes, seed=a.base_seed
        )
    tr0 = h.data[0]
    tr = tr0
    if a.kind != "none" and a.extra > 0:
        files = a.extra_npz.split(",") if a.extra_npz else []
        if files and all(Path(f).exists() for f in files):  # several: pooled in that order
            tx = load_transitions(files[0])
            for f in files[1:]:
                tx = tx.concat(load_transitions(f))
        else:
            fr = extra_frames(cfg, h, a.kind, a.extra, a.extra_seed)
            tx = bottom_transitions(fr, h.cfg.bottom)
            if a.extra_npz:
                save_transitions(tx, a.extra_npz)
        tr = tr0.concat(tx)
    t_data = time.monotonic() - t0
    geo = load_field(cfg)
    pts = make_starts(a.starts, a.seed, geo.size, geo.goal_xy) if a.starts else []
    out: dict[str, Any] = {
        "args": vars(a),
        "transitions": [len(tr0), len(tr)],
        "modules0": h.layers[0].n_modules,
    }
    if a.rebuild:
        h2 = Hierarchy(h.cfg)
        rep = h2.build_layer(0, tr, max_passes=a.max_passes, seed=h.cfg.seed)
        out["modules"] = rep.n_modules
        out["settled"] = rep.settled
    else:
        h2 = Hierarchy(h.cfg)
        h2.data = [tr]
    with EpisodeRunner(cfg, h2, max_s=a.max_s) as r:
        ts = target_state(h2, r.target(a.target))
        flat = flat_for(h2, ts, h2.cfg.layer(0), tr)
        out["flat_goal"] = flat.goal
        out["far"] = far_node(h2, flat, tr)
        print(f"far straight-ahead node: {out['far']}", flush=True)
        if a.starts == 0:
            print(json.dumps(out, default=float))
            return 0
        strategies = ["flat", "bottom"] if a.rebuild else ["flat"]
        for s in strategies:
            recs = []
            for k, p in enumerate(pts):
                pol = _FlatPolicy(h2, flat) if s == "flat" else _StrategyPolicy(h2, ts, 0, None)
                recs.append(r.run(Job(a.target, s, k, p), pol))
            sm = summarize(recs)
            out[s] = {
                "success": sm["successes"],
                "n": sm["n"],
                "time_mean_s": sm["time_mean_s"],
                "times": [round(x.time_s, 1) if x.success else None for x in recs],
            }
            print(
                f"{s}: {sm['successes']}/{sm['n']} mean {sm['time_mean_s']} {out[s]['times']}",
                flush=True,
            )
    out["wall_s"] = time.monotonic() - t0
    out["data_wall_s"] = t_data
    print(json.dumps(out, default=float))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
