"""Does a hierarchy's bottom layer know to drive on at the goal from far? (issue 12)

From far off, facing the goal, the omni image puts the goal on one node (the top row
of the target's column: 3.3-9 m from the goal all look the same) and the wide camera
does not see it. Driving straight on is the only way closer, and the bottom layer
can learn that only from random motion that drove straight from there. For the
bottom module at the target's omni node this prints its Q over the 9 actions at that
far node (and the full-forward action's margin over the best other one), the stored
transitions that start there per main action and where they ended, and how many of
them drove straight (both torques > 0.6, |left - right| < 0.3).

    python bench/far_approach.py --hierarchy DEMO/hierarchy.npz [--targets DEMO/targets.json]

On ``strata demo --seed 23`` (default budget): forward's Q 0.603 against 0.624 for
(-1, 0), one forward-main transition of 160, no straight drive: the robot turned
there and dithered into the back wall.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from controller.learning import bottom_state, load
from controller.learning.contrib import REP_TORQUES
from controller.task import load_targets

FORWARD = int(np.flatnonzero((REP_TORQUES == 1.0).all(axis=1))[0])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hierarchy", required=True)
    ap.add_argument("--targets", help="targets.json (default: beside the hierarchy)")
    ap.add_argument("--target", default="front")
    a = ap.parse_args(argv)
    h = load(a.hierarchy)
    L, tr, b = h.layers[0], h.data[0], h.cfg.bottom
    n = b.grid_n
    tpath = Path(a.targets) if a.targets else Path(a.hierarchy).with_name("targets.json")
    target = next(t for t in load_targets(tpath) if t.name == a.target)
    ts = bottom_state(target.features.views(), b.cameras, n)
    if ts is None:
        raise SystemExit(f"target {a.target}: no camera sees the goal")
    omni0 = b.cameras.index("omni") * n * n
    goal = next(i for i in ts.at if i >= omni0)  # the target's omni node
    far = omni0 + (goal - omni0) % n  # the same column, top row: far, straight ahead
    m = int(np.flatnonzero(L.goals == goal)[0]) if goal in L.goals else None
    print(f"{a.hierarchy}: target {a.target} at {ts.at}; far straight-ahead node {far}")
    if m is None:
        print(f"  no bottom module has its goal at {goal}")
    else:
        q = L.Q[m, far]
        print(
            f"  module {int(L.ids[m])} (goal {goal}): Q at {far} = {np.round(q, 3).tolist()}; "
            f"forward {q[FORWARD]:.3f}, margin over the best other {q[FORWARD] - np.delete(q, FORWARD).max():+.3f}"
        )
    # transitions starting at the far node alone (its nearest node, the wide camera blind)
    keep = tr.s_w > 0
    starts = np.array(
        [
            set(tr.s_idx[k][keep[k]].tolist()) <= set(range(omni0, omni0 + n * n))
            and int(tr.s_idx[k][keep[k]][np.argmax(tr.s_w[k][keep[k]])]) == far
            for k in range(len(tr))
        ]
    )
    torques = np.einsum("nk,nkc->nc", tr.a_w, REP_TORQUES[tr.a_idx])
    main_a = tr.a_idx[np.arange(len(tr)), tr.a_w.argmax(axis=1)]
    straight = (torques.min(axis=1) > 0.6) & (np.abs(torques[:, 0] - torques[:, 1]) < 0.3)
    print(
        f"  {int(starts.sum())} of {len(tr)} transitions start there; "
        f"{int((starts & straight).sum())} drove straight"
    )
    for j in range(len(REP_TORQUES)):
        sel = np.flatnonzero(starts & (main_a == j))
        if sel.size == 0:
            continue
        ends: dict[tuple[int, ...], int] = {}
        for k in sel:
            e = tuple(int(x) for x in tr.s2_at[k] if x >= 0)
            ends[e] = ends.get(e, 0) + 1
        top = sorted(ends.items(), key=lambda kv: -kv[1])[:4]
        print(
            f"    action {tuple(int(x) for x in REP_TORQUES[j])}: {sel.size:3d}, "
            f"mean {tr.dt[sel].mean():.2f} s, ended at {top}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
