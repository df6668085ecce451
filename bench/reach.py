"""How far a single bottom module's greedy policy reaches, against the amount of random motion.

A measurement for docs/evaluation.md: explore at random (the explorer peer's
:class:`RandomHold`) for the longest duration asked, then for each prefix of that
motion learn a flat module toward the target (:class:`FlatQ`, the same learner as
the bottom layer) and run it from the same seeded starts. No self-distribution, so it
is cheap: one fit per duration.

    python bench/reach.py --minutes 6,24 --starts 10 --min-distance 1.5
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import StrataConfig, learning_config, load_config
from controller.evaluation.runner import (
    EpisodeRecord,
    _FlatPolicy,
    make_starts,
    summarize,
    target_state,
)
from controller.field import load_field
from controller.learning import FlatQ, Hierarchy, bottom_transitions
from controller.sim import SimSession, run_episode
from controller.training.simulator import random_frames

log = logging.getLogger(__name__)


def flat_reach(
    cfg: StrataConfig,
    minutes: list[float],
    *,
    starts: int,
    min_distance_m: float,
    max_s: float,
    target: str = "front",
    seed: int = 0,
) -> dict[str, Any]:
    """Per exploration duration (robot minutes): the flat module's success from the starts."""
    lc = learning_config(cfg, seed)
    h = Hierarchy(lc)  # only for its bottom-state settings
    geo = load_field(cfg)
    field_lw, goal = geo.size, geo.goal_xy
    pts = make_starts(starts, seed, field_lw, goal, min_distance_m)
    out: dict[str, Any] = {
        "target": target,
        "starts": starts,
        "min_distance_m": min_distance_m,
        "max_s": max_s,
        "runs": [],
    }
    with SimSession(cfg, seed) as sim:
        dt = sim.period_s
        frames = random_frames(sim, cfg, seed, round(max(minutes) * 60 / dt))
        tgt = sim.record_target(target)
        ts = target_state(h, tgt)
        b = lc.bottom
        for m in sorted(minutes):
            tr = bottom_transitions(frames[: round(m * 60 / dt)], b)
            flat = FlatQ(ts, h.n_bottom_states, h.n_bottom_actions, lc.layer(0))
            flat.learn(tr)
            recs = []
            for k, p in enumerate(pts):
                res = run_episode(
                    sim,
                    _FlatPolicy(h, flat),
                    max_ticks=round(max_s / dt),
                    target=tgt,
                    start=p,
                    track_path=True,
                )
                recs.append(
                    EpisodeRecord(target, "flat", k, p, 0.0, res.success, res.time_s, res.ticks, 0)
                )
            reached_goal = int(tr.reached(flat.layer.goals).sum())
            out["runs"].append(
                {
                    "minutes": m,
                    "transitions": len(tr),
                    "transitions_at_goal": reached_goal,
                    **summarize(recs),
                    "success": [r.success for r in recs],
                    "times": [r.time_s for r in recs],
                }
            )
            log.info("%.0f min: %s", m, out["runs"][-1])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--minutes", default="6,24", help="comma-separated robot minutes of motion")
    ap.add_argument("--starts", type=int, default=10)
    ap.add_argument("--min-distance", type=float, default=1.5)
    ap.add_argument("--max-s", type=float, default=45.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="write the result JSON here")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO)
    logging.getLogger("controller.learning.layer").setLevel(logging.ERROR)
    cfg = load_config(None, seed=args.seed)
    res = flat_reach(
        cfg,
        [float(x) for x in args.minutes.split(",")],
        starts=args.starts,
        min_distance_m=args.min_distance,
        max_s=args.max_s,
        seed=args.seed,
    )
    text = json.dumps(res, indent=1)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    print(text)  # noqa: T201 - a measurement script's output


if __name__ == "__main__":
    main()
