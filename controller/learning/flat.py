"""A flat continuous-Q learner for one target: the baseline of the layered one (issue 4).

One module of the bottom layer whose goal is the target's nearest representative
state, learned from the same experience by the same learner, and its greedy policy.
"""

from __future__ import annotations

import numpy as np

from controller.learning.config import LayerConfig
from controller.learning.contrib import State, torques_from_weights
from controller.learning.errors import LearningError
from controller.learning.layer import FitReport, Layer
from controller.learning.transitions import Transitions


class FlatQ:
    """Continuous Q-learning of one module toward ``target`` (a bottom-layer state)."""

    def __init__(self, target: State, n_states: int, n_actions: int, cfg: LayerConfig | None = None) -> None:
        if not target.at:
            raise LearningError("the flat learner's target must be a known state (with a nearest node)")
        self.target = target
        self.layer = Layer(n_states, n_actions, cfg, level=0)
        self.layer.add_module(int(target.at[0]))

    def learn(self, tr: Transitions) -> FitReport | None:
        """Learn from ``tr`` with the configured learner (fitted: from scratch over ``tr``)."""
        return self.layer.learn(tr)

    def value(self, s: State) -> float:
        """Goal activation g at ``s`` (about gamma ** seconds to the target)."""
        return float(self.layer.activations(s)[0])

    def action(self, s: State) -> np.ndarray:
        """Greedy a* (dense over the representative actions)."""
        return self.layer.greedy(s)[0]

    def torques(self, s: State) -> tuple[float, float]:
        return torques_from_weights(self.action(s))
