"""The demo's budgets: the robot time of every phase and the learner's settings for
that scale (``strata demo --budget``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["BUDGETS", "Budget"]


@dataclass
class Budget:
    """Robot time of every phase, s, and the learner's settings for that scale."""

    name: str
    explore_s: list[float]  # explore0, explore1, ... (the last value repeats upward)
    task_s: float = 90.0
    build_s: float = 1.0  # a build phase's lockstep time after the build (zero torques)
    max_passes: int = 5
    #: robot time of each directed pass over the bottom layer once it is built (its
    #: settled modules run at random, then layer 0 is rebuilt from all its data: issue
    #: 12, docs/evaluation.md "Every seed"); empty: none
    refine_s: list[float] = field(default_factory=list)
    #: learner settings over the library's defaults (which are the measured settings
    #: every budget runs with, docs/demo.md), under a user's file: none for the three
    learning: dict[str, Any] = field(default_factory=dict)

    def explore(self, level: int) -> float:
        return self.explore_s[min(level, len(self.explore_s) - 1)]

    def robot_s(self, n_layers: int) -> float:
        """Robot time of a run that builds ``n_layers`` layers: an exploration and a
        build phase per layer, then the task (what the phases' ``robot_s`` sum to)."""
        layers = sum(self.explore(k) + self.build_s for k in range(n_layers))
        return layers + sum(r + self.build_s for r in self.refine_s) + self.task_s

    def plan(self) -> str:
        """The planned robot time, from the budget: the number of layers is found by the
        run (it stops when a layer holds one module), so per layer and in total for
        as many layers as ``explore_s`` names."""
        n = len(self.explore_s)
        per = " + ".join(f"{s / 60:g}" for s in self.explore_s)
        refine = (
            f", then {' + '.join(f'{s / 60:g}' for s in self.refine_s)} min of layer 0's "
            "modules at random and layer 0 rebuilt"
            if self.refine_s
            else ""
        )
        return (
            f"exploration {per} min for layers 0-{n - 1} ({self.explore_s[-1] / 60:g} min for "
            f"each layer above){refine}, {self.build_s:g} s per build, task {self.task_s / 60:g} min: "
            f"{self.robot_s(n) / 60:.1f} min of robot time for {n} layers"
        )


#: the robot time of each is ``Budget.plan()``; default: <= 10 min wall on 2 cores (bench/demo.py)
BUDGETS: dict[str, Budget] = {
    "small": Budget("small", [240.0, 180.0, 120.0], task_s=60.0, max_passes=2),
    "default": Budget("default", [720.0, 540.0, 360.0, 240.0], task_s=90.0, max_passes=3),
    "paper": Budget("paper", [3600.0, 2100.0, 1200.0, 600.0], task_s=120.0, max_passes=5),
}
