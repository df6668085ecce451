"""Square against polar omni nodes on the same recorded random motion (issue 12 item 0).

Re-cuts a demo's bottom-layer exploration log (``explore0.mcap``: every tick's goal
centroids and torques) into transitions with each variant's ``[learning.bottom]``
settings (the same cut the learner uses, so the SMDP steps end where that variant's
nearest node changes), fits the flat module toward the target (one bottom module, the
bottom layer's learner and settings), and runs its greedy policy from the seeded far,
facing-away starts of ``strata evaluate`` (same ``--seed``, ``--max-s``).

    python bench/omni_grid.py --log S23/explore0.mcap --starts 12 --seed 7 --max-s 45 \\
        --variant "" --variant omni_grid=polar --variant omni_grid=polar,omni_sectors=12 \\
        --variant omni_grid=polar,omni_rings=0.3/0.4/0.44/0.46
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.refit import _name, parse_variant, run_flat
from controller.config import ConfigError, learning_config, load_config
from controller.evaluation.runner import (
    EpisodeRunner,
    flat_for,
    make_starts,
    summarize,
    target_state,
)
from controller.field import load_field
from controller.learning import Hierarchy
from controller.learning.config import LearningConfig
from controller.learning.errors import LearningError
from controller.learning.transitions import bottom_transitions
from controller.training.from_log import frames_from_log


def run(
    log: str,
    variants: list[dict[str, Any]],
    *,
    starts: int,
    seed: int,
    target: str,
    max_s: float,
    config: str | None = None,
    show: bool = True,
) -> list[dict[str, Any]]:
    lf = frames_from_log(log)
    base = learning_config(lf.config, lf.seed)
    cfg = load_config(config)
    geo = load_field(cfg)
    pts = make_starts(starts, seed, geo.size, geo.goal_xy)
    rows = []
    for v in variants:
        d = base.to_dict()
        d["bottom"].update(v)
        lcfg = LearningConfig.from_dict(d)
        t0 = time.monotonic()
        tr = bottom_transitions(lf.frames, lcfg.bottom)
        h = Hierarchy(lcfg)
        h.data = [tr]
        with EpisodeRunner(cfg, h, max_s=max_s) as r:
            ts = target_state(h, r.target(target))
            flat = flat_for(h, ts, lcfg.layer(0), tr)
            n_goal = int(tr.reached([flat.goal]).sum())
            recs = run_flat(r, h, flat, target, pts, f"{_name(v)}: ", show)
        rows.append(
            {
                "variant": v,
                "states": h.n_bottom_states,
                "transitions": len(tr),
                "goal": flat.goal,
                "goal_transitions": n_goal,
                **summarize(recs),
                "wall_s": time.monotonic() - t0,
                "times": [round(x.time_s, 1) if x.success else None for x in recs],
            }
        )
        if show:
            print(_row(rows[-1]), file=sys.stderr, flush=True)
    return rows


def _row(r: dict[str, Any]) -> str:
    t = r["time_mean_s"]
    return (
        f"{_name(r['variant']):<50} {r['states']:>6} {r['transitions']:>7} {r['goal']:>5}"
        f" {r['goal_transitions']:>6} {r['successes']:>3}/{r['n']:<3} "
        f"{(f'{t:.1f} s' if t is not None else '-'):>7}"
    )


def _lists(v: dict[str, Any]) -> dict[str, Any]:
    """``omni_rings=0.3/0.4/0.45`` (a list; commas separate the settings) -> a list of numbers."""
    if isinstance(v.get("omni_rings"), str):
        v["omni_rings"] = [float(x) for x in v["omni_rings"].split("/")]
    return v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--log", required=True, help="a demo's explore0.mcap")
    ap.add_argument("--variant", action="append", default=None, help="[learning.bottom] KEY=V,...")
    ap.add_argument("--starts", type=int, default=12)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--target", default="front")
    ap.add_argument("--max-s", type=float, default=45.0)
    ap.add_argument("--config", default=None)
    ap.add_argument("-q", "--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        variants = [_lists(parse_variant(t)) for t in (a.variant or [""])]
        rows = run(
            a.log,
            variants,
            starts=a.starts,
            seed=a.seed,
            target=a.target,
            max_s=a.max_s,
            config=a.config,
            show=not a.quiet,
        )
    except (ConfigError, LearningError, OSError) as exc:
        print(f"omni_grid: {exc}", file=sys.stderr)
        return 2
    print(f"{a.log}, target {a.target}, {a.starts} starts of seed {a.seed}, at most {a.max_s:g} s")
    print(
        f"{'variant':<50} {'states':>6} {'trans.':>7} {'goal':>5} {'->goal':>6} {'reached':>7} {'time':>7}"
    )
    for r in rows:
        print(_row(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
