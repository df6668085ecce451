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
  same), and which action leads;
- the flat module's Q row and greedy action at the far nodes and the goal's column
  (``--rows``);
- with ``--sources N``: where node N's fitted Q comes from. The fit is a weighted mean
  of the targets of every transition whose start state touches N, and a start touches
  N with a small weight from a neighbouring node (bilinear interpolation): per action,
  the weight and mean target of those transitions by the start's nearest node in N's
  camera (N itself, the module's goal, ...), and how many of them end at the goal;
- with ``--episode K``: the flat learner's episode from start K of ``--eval-seed``
  (``bench/explore_seeds.py``'s starts), every ``--every`` ticks: the omni view, the
  nodes and their weights, the torque and the robot's pose, then where it ended.

    python bench/far_node.py --npz CACHE/default-101.npz
    python bench/far_node.py --npz CACHE/default-101.npz --episode 1
    python bench/far_node.py --npz CACHE/default-101.npz --sources 85
    python bench/far_node.py --npz CACHE/default-101.npz --sources 85 --goal-starts skip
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

from explore_seeds import fit_bench, start_nearest, starts_at_goal  # noqa: E402

from controller.config import StrataConfig, learning_config, load_config, parse_overrides  # noqa: E402
from controller.evaluation.runner import (  # noqa: E402
    EpisodeRunner,
    Job,
    _FlatPolicy,
    flat_for,
    make_starts,
)
from controller.field import load_field  # noqa: E402
from controller.learning import FlatQ, Hierarchy  # noqa: E402
from controller.learning.contrib import REP_TORQUES  # noqa: E402
from controller.learning.layer import Layer, _pairs  # noqa: E402
from controller.learning.transition_store import load_transitions  # noqa: E402
from controller.learning.transitions import Transitions  # noqa: E402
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
    ap.add_argument("--rows", default="84,85,86,93,94,95,103", help="nodes whose Q row to print")
    ap.add_argument(
        "--goal-starts",
        choices=("keep", "skip"),
        default="keep",
        help="skip: fit as explore_seeds' goal_starts=skip (without each module's transitions from its goal)",
    )
    ap.add_argument(
        "--nearest-starts",
        action="store_true",
        help="fit as explore_seeds' starts=nearest (each start on its nearest node per camera)",
    )
    ap.add_argument("--sources", type=int, default=None, help="where node N's fitted Q comes from")
    ap.add_argument("--episode", type=int, default=None, help="trace the flat episode from start K")
    ap.add_argument("--starts", type=int, default=12)
    ap.add_argument("--eval-seed", type=int, default=907)
    ap.add_argument("--max-s", type=float, default=45.0)
    ap.add_argument("--every", type=int, default=15, help="ticks between trace lines")
    a = ap.parse_args(argv)
    cfg = load_config(None, overrides=parse_overrides(a.set) if a.set else None)
    lc = learning_config(cfg)
    tr = load_transitions(a.npz)
    if a.goal_starts == "skip" or a.nearest_starts:
        skip, near = a.goal_starts == "skip", a.nearest_starts
        Layer.fit = fit_bench(lc.bottom.grid_n**2, skip, near)  # type: ignore[method-assign]
    far = lc.bottom.state(Features(None, FAR_UV, 82.0).views())  # 82 px: the goal 7-8 m out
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
    Q = flat.layer.Q[0]
    for n in (int(x) for x in a.rows.split(",") if x):
        print(
            f"node {n:3d}: greedy {REP_TORQUES[int(np.argmax(Q[n]))]}, Q per action "
            f"{np.round(Q[n], 3).tolist()}"
        )
    if a.sources is not None:
        sources(lc.bottom.grid_n**2, tr, flat, a.sources, skip=a.goal_starts == "skip")
    if a.episode is not None:
        trace(cfg, tr, flat, a)
    return 0


def sources(block: int, tr: Transitions, flat: FlatQ, node: int, skip: bool = False) -> None:
    """Per action, the transitions behind ``node``'s fitted Q, by the start's nearest node
    (``skip``: without those that start at the goal, as the fit left them out)."""
    lay = flat.layer
    Q, A = lay.Q[0], lay.n_actions
    goal = np.array([flat.goal])
    done = tr.reached(goal)[:, 0]
    T = lay._targets(lay.Q[:1], goal, tr)[0]  # the fit's targets, at its fixed point
    col, seen = start_nearest(tr, block, node // block)
    near = np.where(seen, tr.s_idx[np.arange(len(tr)), col], -1)
    f, c, nrep = _pairs(tr, A)
    if skip:
        c = c * ~starts_at_goal(tr, goal, block)[0, nrep]
    print(
        f"node {node}'s Q (flat module, goal {flat.goal}): weight and mean target by the start's nearest node"
    )
    for j in range(A):
        sel = f == node * A + j
        sel &= c > 0
        n, w = nrep[sel], c[sel]
        by: collections.Counter[int] = collections.Counter()
        for x, wx in zip(near[n].tolist(), w.tolist(), strict=True):
            by[x] += wx
        parts = []
        for x, wx in by.most_common(4):
            m = near[n] == x
            t = float((w[m] * T[n][m]).sum() / w[m].sum())
            d = float((w[m] * done[n][m]).sum() / w[m].sum())
            parts.append(
                f"{x}{'(goal)' if x == flat.goal else ''} w {wx:.1f} T {t:.3f} ends at goal {d:.0%}"
            )
        print(
            f"  {str(REP_TORQUES[j]):10s} Q {Q[node, j]:.3f} weight {w.sum():5.1f}: "
            + "; ".join(parts)
        )


def trace(cfg: StrataConfig, tr: Transitions, flat: FlatQ, a: argparse.Namespace) -> None:
    """The flat learner's episode from start ``a.episode``, a line every ``a.every`` ticks."""
    lc = learning_config(cfg)
    h = Hierarchy(lc)
    h.data = [tr]
    geo = load_field(cfg)
    starts = make_starts(a.starts, a.eval_seed, geo.size, geo.goal_xy)
    start = starts[a.episode]
    with EpisodeRunner(cfg, h, max_s=a.max_s) as r:

        class Traced(_FlatPolicy):
            def __call__(self, feats: Features, tick: int) -> tuple[float, float]:
                t = super().__call__(feats, tick)
                if tick % a.every == 0:
                    st = lc.bottom.state(feats.views())
                    omni = feats.views().get("omni")
                    nodes = (
                        []
                        if st is None
                        else list(zip(st.idx.tolist(), np.round(st.w, 2).tolist(), strict=True))
                    )
                    x, y, yaw = r.sim.pose()
                    print(
                        f"t {tick * r.sim.period_s:5.1f} s: omni "
                        f"{None if omni is None else tuple(round(v, 2) for v in omni)}, at "
                        f"{None if st is None else st.at}, nodes {nodes}, torque "
                        f"({t[0]:+.2f}, {t[1]:+.2f}), pose ({x:+.2f}, {y:+.2f}, {yaw:+.2f})"
                    )
                return t

        pol = Traced(h, flat)
        print(f"start {a.episode}: {tuple(round(v, 2) for v in start)}")
        rec = r.run(Job(a.target, "flat", a.episode, start), pol)
        print(f"held {rec.success}, ended {rec.end_goal_distance_m:.2f} m from the goal's centre")


if __name__ == "__main__":
    raise SystemExit(main())
