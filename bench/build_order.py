"""How much of layer 0's module count is the order its transitions are swept in.

The build (``Hierarchy.build_layer``) sweeps the stored transitions' end states in their
recorded order and adds, moves or deletes a module at each (the paper's
self-distribution, steps 1-7); every module is fitted from all of them. So the same
transitions in another order can give another count. This builds layer 0 from one
``data0.npz`` (a demo's, or ``bench/fleet_demo.py --layer0 --out DIR``'s) in its
recorded order, reversed, with its two halves swapped (a pool of several robots, whose
file keeps each transition's robot: the robots' parts in reverse order instead) and in
``--shuffles`` random orders, with the demo's settings for the
seed and budget the data was explored with, and prints each count and their spread.

    python bench/build_order.py --npz DIR/layer0-s10-n1/data0.npz --seed 10 [--shuffles 4]

The last line is ``recorded=C min=A max=B spread=S`` (S: (max - min) / recorded).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import learning_config  # noqa: E402
from controller.demo.pipeline import BUDGETS, demo_config  # noqa: E402
from controller.learning import Hierarchy  # noqa: E402
from controller.learning.transition_store import load_transitions  # noqa: E402


def orders(n: int, shuffles: int, seed: int, robot: np.ndarray | None) -> dict[str, np.ndarray]:
    half = n // 2
    out = {"recorded": np.arange(n), "reversed": np.arange(n)[::-1].copy()}
    if robot is not None and len(np.unique(robot)) > 1:
        # the pool is robot 0's transitions, then robot 1's, ...: the last robot's first
        out["robots reversed"] = np.concatenate(
            [np.flatnonzero(robot == r) for r in np.unique(robot)[::-1]]
        )
    else:
        out["halves swapped"] = np.r_[np.arange(half, n), np.arange(half)]
    rng = np.random.default_rng(seed)
    for k in range(shuffles):
        out[f"shuffled {k}"] = rng.permutation(n)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--npz", required=True, help="layer 0's transitions (data0.npz)")
    ap.add_argument(
        "--seed", type=int, required=True, help="the demo seed the data was explored with"
    )
    ap.add_argument("--budget", choices=list(BUDGETS), default="small")
    ap.add_argument("--shuffles", type=int, default=4)
    a = ap.parse_args(argv)
    b = BUDGETS[a.budget]
    cfg = demo_config(a.seed, b)
    tr = load_transitions(a.npz)
    with np.load(a.npz) as z:
        robot = np.asarray(z["robot"]) if "robot" in z.files else None
    print(f"{a.npz}: {len(tr)} transitions; demo seed {a.seed}, budget {a.budget}", flush=True)
    counts: dict[str, int] = {}
    for name, perm in orders(len(tr), a.shuffles, a.seed, robot).items():
        t0 = time.monotonic()
        h = Hierarchy(learning_config(cfg, seed=a.seed * 100 + 2))  # build0's seed in the demo
        rep = h.build_layer(0, tr.subset(perm), max_passes=b.max_passes)
        counts[name] = rep.n_modules
        print(
            f"  {name:<15} {rep.n_modules:4d} modules, {rep.passes} passes, "
            f"settled={rep.settled}, {time.monotonic() - t0:.1f} s",
            flush=True,
        )
    rec, lo, hi = counts["recorded"], min(counts.values()), max(counts.values())
    print(f"recorded={rec} min={lo} max={hi} spread={(hi - lo) / rec:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
