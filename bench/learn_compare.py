"""Which learner, which transitions: measured in known-answer grid worlds.

A grid world with sub-cell frames (30 Hz frames, 1 cell per second, so a state sits in
one cell for 30 frames, as a camera centroid does), random motion with actions held
0.3-3 s (as ALGORITHM.md 8's stand-in), discount 0.7 per second, one module whose goal is a fixed node. For every
learner (fitted iteration with V by eq. (3) or node-max, online averager, online eq. (4))
and both cuts (per-frame, SMDP) it prints:
- err: the largest |g(node) - gamma^(seconds to reach the goal)| over the nodes;
- reach: the share of random starts from which the greedy policy reaches the goal
  (within 3x the shortest time), re-deciding every frame;
- secs: learning time.

    python bench/learn_compare.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from controller.learning import LayerConfig  # noqa: E402
from controller.learning.gridworld import GridWorld  # noqa: E402
from controller.learning.layer import Layer  # noqa: E402

GAMMA = 0.7  # per second
DT = 1 / 30  # s per frame
SPEED = 1.0  # cells per second


def known_g(world: GridWorld, node: int, goal: int) -> float:
    """gamma ** seconds from node to the goal's cell (nearest node = goal) at full speed."""
    d = world.distance(node, goal)
    if d == 0:
        return 1.0
    frames = int(np.ceil((d - 0.5) / (SPEED * DT) - 1e-9))
    return GAMMA ** (frames * DT)


LEARNERS = {
    "fitted eq3": dict(learner="fitted", v_form="eq3"),
    "fitted node_max": dict(learner="fitted", v_form="node_max"),
    "online averager": dict(learner="online", online_form="averager", alpha=0.1),
    "online eq4": dict(learner="online", online_form="eq4", alpha=0.1),
}


def run(world: GridWorld, goal: int, n_frames: int, passes: int, seed: int) -> list[tuple]:
    rows = []
    for cut_mode in ("frame", "smdp"):
        tr = world.random_transitions(
            n_frames, seed=seed, hold=(9, 90), mode=cut_mode, max_step_s=3.0
        )
        for name, kw in LEARNERS.items():
            L = Layer(world.n_states, 9, LayerConfig(gamma=GAMMA, fitted_max_iter=300, **kw))
            L.add_module(goal)
            t0 = time.perf_counter()
            if kw["learner"] == "fitted":
                L.fit(tr)
            else:
                for _ in range(passes):
                    L.update_online(tr)
            secs = time.perf_counter() - t0
            G = L.rep_activations()[0]
            err = max(abs(G[i] - known_g(world, i, goal)) for i in range(world.n_states))
            qmax = float(L.Q.max())
            rng = np.random.default_rng(seed + 1)
            starts = [int(i) for i in rng.choice(world.n_states, size=30) if i != goal]
            ok = 0
            for s0 in starts:
                limit = int(3 * world.distance(s0, goal) / (SPEED * DT)) + 8
                reached, _ = world.rollout(lambda s, L=L: L.greedy(s)[0], s0, goal, limit)
                ok += reached
            rows.append((cut_mode, name, len(tr), err, qmax, ok / len(starts), secs))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    n_frames = 20_000 if args.quick else 60_000
    passes = 2 if args.quick else 5
    worlds = [
        ("corridor 12", GridWorld(12, 1, speed=SPEED, dt=DT), 3),
        ("grid 6x6", GridWorld(6, 6, speed=SPEED, dt=DT), 14),
    ]
    print(
        f"gamma {GAMMA}/s, {DT} s frames, {SPEED * DT} cell/frame, {n_frames} frames of random motion, "
        f"online: {passes} passes, alpha 0.1"
    )
    print(
        f"{'world':12s} {'cut':6s} {'learner':16s} {'N':>6s} {'err':>6s} {'maxQ':>6s} {'reach':>6s} {'secs':>6s}"
    )
    for wname, world, goal in worlds:
        for cut_mode, name, n, err, qmax, reach, secs in run(world, goal, n_frames, passes, seed=0):
            print(
                f"{wname:12s} {cut_mode:6s} {name:16s} {n:6d} {err:6.3f} {qmax:6.3f} {reach:6.0%} {secs:6.2f}"
            )


if __name__ == "__main__":
    main()
