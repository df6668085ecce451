"""What the bottom data says at the far straight-ahead node (issue 12 item 0).

From stored bottom transitions (``--npz``: a file ``bench/explore_seeds.py --cache``
keeps, or a demo's ``data0.npz``) with the settings they were cut with (``--set``
dotted KEY=V, as ``explore_seeds``' variant), it fits the flat module for ``--target``
and prints, at the omni node where the goal is far and straight ahead (node 85: the
top row of the goal's omni column, 3.3-9 m on this field):

- the transitions starting there (where the one before ended), how many have full
  forward as their main action, and where those end; how many end at each of the
  target's nodes;
- the flat module's Q per representative action there, for omni goal areas from far
  to near (with a range block the area changes the state; without, every row is the
  same), and which action leads.

    python bench/far_node.py --npz CACHE/default-101.npz
    python bench/far_node.py --npz "CACHE/learning.bottom.omni_range=9-101.npz" \\
        --set learning.bottom.omni_range=9
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import learning_config, load_config, parse_overrides  # noqa: E402
from controller.evaluation.runner import flat_for  # noqa: E402
from controller.learning import FlatQ, Hierarchy  # noqa: E402
from controller.learning.contrib import REP_TORQUES  # noqa: E402
from controller.learning.transition_store import load_transitions  # noqa: E402
from controller.sim import SimSession  # noqa: E402
from controller.task import Features  # noqa: E402

FORWARD = int(np.flatnonzero((REP_TORQUES == 1.0).all(axis=1))[0])
FAR_UV = (0.5, 0.05)  # the omni centroid with the goal far and straight ahead


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--npz", required=True)
    ap.add_argument("--set", action="append", default=[], help="dotted KEY=V the data was cut with")
    ap.add_argument("--target", default="front")
    ap.add_argument("--areas", default="82,150,300,455,860")
    a = ap.parse_args(argv)
    cfg = load_config(None, overrides=parse_overrides(a.set) if a.set else None)
    lc = learning_config(cfg)
    tr = load_transitions(a.npz)
    far = lc.bottom.state(Features(None, FAR_UV).views())
    assert far is not None
    node = far.at[0]
    ends = [tuple(int(x) for x in r if x >= 0) for r in tr.s2_at]
    main_a = tr.a_idx[np.arange(len(tr)), tr.a_w.argmax(axis=1)]
    starts = [None, *ends[:-1]]
    from_far = [k for k, s in enumerate(starts) if s is not None and node in s]
    fwd = collections.Counter(ends[k] for k in from_far if main_a[k] == FORWARD)
    print(
        f"{len(tr)} transitions; from node {node}: {len(from_far)}, with full forward "
        f"{sum(fwd.values())}, ending at {dict(fwd)}"
    )
    h = Hierarchy(lc)
    with SimSession(cfg) as s:
        t = s.record_target(a.target)
    ts = lc.bottom.state(t.features.views())
    assert ts is not None
    flat = flat_for(h, ts, tr=tr)
    ending = dict(zip(ts.at, FlatQ.goal_counts(ts, tr).tolist(), strict=True))
    print(
        f"flat module for {a.target!r}: goal node {flat.goal} (target nodes {ts.at}; "
        f"transitions ending at each {ending})"
    )
    for area in (float(x) for x in a.areas.split(",")):
        st = lc.bottom.state(Features(None, FAR_UV, area).views())
        assert st is not None
        q = flat.layer.Q[0][st.idx].T @ st.w
        best = int(np.argmax(q))
        print(
            f"omni area {area:6.0f} px: Q forward {q[FORWARD]:.3f}, best {REP_TORQUES[best]} "
            f"{q[best]:.3f}, every action {np.round(q, 3).tolist()}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
