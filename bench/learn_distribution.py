"""Figures and numbers of self-distribution and of the climb, in the known-answer worlds.

1. Self-distribution on a 12 x 12 grid (blurred states, so S_neighbor holds several
   states) from 8000 steps of random motion: module count over the sweeps, the goals,
   and the coefficient of variation of the nearest-neighbour spacing of the goals
   against random placements of as many goals. -> docs/img/learning_distribution.png
2. A corridor of 48 cells, four times one bottom module's horizon: the layers built,
   and one task from one end to a target near the other: the layer chosen at every step
   and each layer's candidate max Q against theta_Q (the paper's figs. 9-12).
   -> docs/img/learning_climb.png

    python bench/learn_distribution.py [--out docs/img]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from controller.learning import Hierarchy, LearningConfig, TaskStrategy  # noqa: E402
from controller.learning.gridworld import GridWorld  # noqa: E402

CORRIDOR_CFG = {
    "seed": 3,
    "bottom_layer": {
        "gamma": 0.8,
        "value_floor": 0.1,
        "theta_add": 0.5,
        "theta_del": 0.95,
        "min_updates": 0,
    },
    "upper_layer": {
        "gamma": 0.7,
        "discount_per": "step",
        "theta_add": 0.45,
        "theta_del": 0.9,
        "min_updates": 0,
    },
    "upper": {"top_k": 1, "stall_s": 6.0, "step_max_s": 60.0, "explore_min_g": 0.3},
    "strategy": {"theta_q": 0.5},
}


def nn_cv(world: GridWorld, goals) -> float:
    d = np.array([min(world.distance(a, b) for b in goals if b != a) for a in goals])
    return float(d.std() / d.mean())


def distribution(out: Path) -> None:
    world = GridWorld(12, 12, blur=0.6)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for k, (theta_add, colour) in enumerate(((0.5, "C0"), (0.6, "C1"))):
        cfg = LearningConfig.from_dict(
            {
                "bottom_layer": {
                    "gamma": 0.8,
                    "theta_add": theta_add,
                    "theta_del": 0.9,
                    "min_updates": 0,
                }
            }
        )
        h = Hierarchy(cfg, world.n_states, 9)
        tr = world.random_transitions(8000, seed=1, hold=(1, 3))
        rep = h.build_layer(0, tr, max_passes=6)
        goals = h.layers[0].goals
        cv = nn_cv(world, goals)
        rng = np.random.default_rng(0)
        rcv = float(
            np.mean(
                [
                    nn_cv(world, rng.choice(world.n_states, goals.size, replace=False))
                    for _ in range(200)
                ]
            )
        )
        kinds = rep.kinds()
        print(
            f"grid 12x12, theta_add {theta_add}: {rep.n_modules} modules after {rep.passes} passes "
            f"(settled={rep.settled}; {kinds['add']} add, {kinds['move']} move, {kinds['delete']} delete), "
            f"spacing CV {cv:.3f} vs {rcv:.3f} for random goals"
        )
        axes[0].step(
            np.array(rep.count_steps) / len(tr),
            rep.counts,
            where="post",
            color=colour,
            label=f"theta_add {theta_add}: CV {cv:.2f} (random {rcv:.2f})",
        )
        ax = axes[1 + k]
        xy = np.array([world.xy(g) for g in goals])
        ax.scatter(xy[:, 0], xy[:, 1], s=60, color=colour)
        ax.set_xlim(-0.5, 11.5)
        ax.set_ylim(-0.5, 11.5)
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"goals, theta_add {theta_add}: {goals.size} modules")
    axes[0].set_xlabel("sweeps over the 8000 stored transitions")
    axes[0].set_ylabel("modules")
    axes[0].legend(fontsize=8)
    axes[0].set_title("module count during self-distribution")
    fig.tight_layout()
    fig.savefig(out / "learning_distribution.png", dpi=90)
    plt.close(fig)


def climb(out: Path) -> None:
    world = GridWorld(48, 1)
    h = Hierarchy(LearningConfig.from_dict(CORRIDOR_CFG), world.n_states, 9)
    h.build_layer(0, world.random_transitions(12000, seed=3, hold=(1, 3)))
    while h.needs_layer():
        lv = len(h.layers)
        ex = h.explorer(lv)
        s, _ = world.reset(seed=3 + lv)
        while len(ex.items) < 700:
            s, *_ = world.step(ex.step(s, world.dt).action)
        rep = h.build_layer(lv, ex.transitions())
        print(
            f"layer {lv}: {rep.n_modules} modules from {len(ex.items)} exploration steps {ex.outcomes}"
        )
    counts = [L.n_modules for L in h.layers]
    print(f"corridor 48: layers {counts}")
    goals0 = sorted(world.xy(g)[0] for g in h.layers[0].goals)
    target = goals0[-1]
    strat = TaskStrategy(h, world.state_of((target, 0)))
    s, _ = world.reset(options={"node": 0})
    levels, qs, pos = [], [], []
    for _ in range(150):
        if target in s.at:
            break
        d = strat.decide(s)
        levels.append(d.chosen_level)
        qs.append([ld.candidate_q if ld.considered else np.nan for ld in d.layers])
        pos.append(s.at[0])
        s, *_ = world.step(d.action)
    reached = target in s.at
    print(
        f"task 0 -> {target}: reached={reached} in {len(levels)} steps; chosen layer per step: "
        f"{''.join(str(x) for x in levels)}"
    )
    qs = np.array(qs)
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    axes[0].step(range(len(levels)), levels, where="post", color="k")
    axes[0].set_ylabel("layer in charge")
    axes[0].set_yticks(range(len(h.layers)))
    ax2 = axes[0].twinx()
    ax2.plot(pos, color="C2", alpha=0.6)
    ax2.set_ylabel("position (cell)", color="C2")
    for lv in range(qs.shape[1]):
        axes[1].plot(qs[:, lv], label=f"layer {lv} candidate ({counts[lv]} modules)")
    axes[1].axhline(strat.theta_q, color="gray", ls="--", label="theta_Q")
    axes[1].set_ylabel("max Q here")
    axes[1].set_xlabel("control step")
    axes[1].legend(fontsize=8)
    axes[0].set_title(f"climb and hand-down, corridor of 48 cells, target at {target}")
    fig.tight_layout()
    fig.savefig(out / "learning_climb.png", dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent.parent / "docs" / "img"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    distribution(out)
    climb(out)


if __name__ == "__main__":
    main()
