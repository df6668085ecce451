"""The demo's budgets: the robot time of every phase and the learner's settings for
that scale (``strata demo --budget``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["BUDGETS", "DEMO_LEARNING", "Budget"]


@dataclass
class Budget:
    """Robot time of every phase, s, and the learner's settings for that scale."""

    name: str
    explore_s: list[float]  # explore0, explore1, ... (the last value repeats upward)
    task_s: float = 90.0
    build_s: float = 1.0  # a build phase's lockstep time after the build (zero torques)
    max_passes: int = 5
    learning: dict[str, Any] = field(default_factory=dict)

    def explore(self, level: int) -> float:
        return self.explore_s[min(level, len(self.explore_s) - 1)]

    def robot_s(self, n_layers: int) -> float:
        """Robot time of a run that builds ``n_layers`` layers: an exploration and a
        build phase per layer, then the task (what the phases' ``robot_s`` sum to)."""
        return sum(self.explore(k) + self.build_s for k in range(n_layers)) + self.task_s

    def plan(self) -> str:
        """The planned robot time, from the budget: the number of layers is found by the
        run (it stops when a layer holds one module), so per layer and in total for
        as many layers as ``explore_s`` names."""
        n = len(self.explore_s)
        per = " + ".join(f"{s / 60:g}" for s in self.explore_s)
        return (
            f"exploration {per} min for layers 0-{n - 1} ({self.explore_s[-1] / 60:g} min for "
            f"each layer above), {self.build_s:g} s per build, task {self.task_s / 60:g} min: "
            f"{self.robot_s(n) / 60:.1f} min of robot time for {n} layers"
        )


#: The learner's settings the demo runs with (docs/demo.md has the measurements): a
#: bottom discount of 0.9 per SMDP step, not per second (on the paper budget's 60 min of
#: motion the per-second discount's greedy policy turned on the spot from every far
#: start, 0/12, and 12/12 per step: docs/evaluation.md), theta_add 0.85 and a move
#: margin of 0.05 (without it every small goal move refits a module), fitted iteration
#: capped, and the paper's strategy test alone (see below).
DEMO_LEARNING: dict[str, Any] = {
    "bottom_layer": {
        "gamma": 0.9,
        "discount_per": "step",
        "theta_add": 0.85,
        "fitted_max_iter": 60,
        "fitted_tol": 1e-3,
        "move_margin": 0.05,
    },
    "upper_layer": {"fitted_max_iter": 100, "fitted_tol": 1e-3},
    # the paper's test alone (Q >= theta_Q): with the progress test too, a layer whose
    # candidate sits at its goal ends the climb there, and on seed 0 (per-second bottom
    # discount) layer 0 ran from the start with no climb at all (docs/demo.md)
    "strategy": {"require_progress": False},
}

#: the robot time of each is ``Budget.plan()``; default: <= 10 min wall on 2 cores (bench/demo.py)
BUDGETS: dict[str, Budget] = {
    "small": Budget(
        "small", [240.0, 180.0, 120.0], task_s=60.0, max_passes=2, learning=DEMO_LEARNING
    ),
    "default": Budget(
        "default", [720.0, 540.0, 360.0, 240.0], task_s=90.0, max_passes=3, learning=DEMO_LEARNING
    ),
    "paper": Budget(
        "paper", [3600.0, 2100.0, 1200.0, 600.0], task_s=120.0, max_passes=5, learning=DEMO_LEARNING
    ),
}
