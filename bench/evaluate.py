"""Evaluation throughput: episodes/s and ticks/s of in-process episodes, 1 and 2 workers.

    python bench/evaluate.py --hierarchy H.npz [--starts 4] [--max-s 20]

Prints ticks/s and episodes/s of ``strata evaluate``'s episode runner (the layered
strategy on "front" from far starts), serially and with two worker processes, and
checks that both give the same results.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controller.config import load_config  # noqa: E402
from controller.evaluation.runner import Job, make_starts, run_jobs  # noqa: E402
from controller.field import load_field  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hierarchy", required=True)
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--max-s", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    logging.getLogger("controller.learning.layer").setLevel(logging.ERROR)
    cfg = load_config(None, seed=args.seed)
    geo = load_field(cfg)
    field_lw, goal = geo.size, geo.goal_xy
    starts = make_starts(args.starts, args.seed, field_lw, goal)
    jobs = [Job("front", s, k, p) for s in ("layered", "bottom") for k, p in enumerate(starts)]
    results = {}
    for workers in (1, 2):
        t0 = time.monotonic()
        recs = run_jobs(cfg, args.hierarchy, jobs, max_s=args.max_s, workers=workers)
        wall = time.monotonic() - t0
        ticks = sum(r.ticks for r in recs)
        results[workers] = [(r.success, r.ticks) for r in recs]
        print(
            f"{workers} worker(s): {len(recs)} episodes, {ticks} ticks in {wall:.1f} s wall: "
            f"{ticks / wall:.0f} ticks/s, {len(recs) / wall:.2f} episodes/s (incl. start-up)"
        )
    print("serial == 2 workers:", results[1] == results[2])


if __name__ == "__main__":
    main()
