"""Upper-layer state: the most active lower module (top_k 1) or a blended pattern (2, 4).

In the corridor of 48 cells of the layering test (bottom horizon 10 cells), builds the
hierarchy with each ``upper.top_k`` and runs the task strategy from 12 far starts
(>= 24 cells) to targets at bottom goals; prints the layers and the tasks reached.

    python bench/learn_upper_state.py
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests", "learning"))

import test_hierarchy as th  # noqa: E402  (the test's world and builder, reused as is)


def main() -> None:
    base = dict(th.CFG)
    for top_k in (1, 2, 4):
        th.CFG = {**base, "upper": {**base["upper"], "top_k": top_k}}
        h, world, reports = th.build()
        pairs = th.far_pairs(h, world)
        ok = sum(th.rollout(h, world, a, b, None)[0] for a, b in pairs)
        ok0 = sum(th.rollout(h, world, a, b, 0)[0] for a, b in pairs)
        print(
            f"top_k {top_k}: layers {[L.n_modules for L in h.layers]}, layered strategy reached "
            f"{ok}/{len(pairs)}, bottom-only {ok0}/{len(pairs)}"
        )
    th.CFG = base


if __name__ == "__main__":
    main()
