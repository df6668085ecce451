"""A flat continuous-Q learner for one target: the baseline of the layered one.

One module of the bottom layer whose goal is one of the target's nearest
representative states (one per camera that sees the goal), learned from the same
experience by the same learner, and its greedy policy. Which of the target's nodes:
by default the one the experience reaches most often (:func:`best_goal`), since a
module learns only from transitions that end at its goal (measured in
docs/evaluation.md, "The flat baseline").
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

    def __init__(
        self,
        target: State,
        n_states: int,
        n_actions: int,
        cfg: LayerConfig | None = None,
        goal: int | None = None,
    ) -> None:
        if not target.at:
            raise LearningError(
                "the flat learner's target must be a known state (with a nearest node)"
            )
        if goal is not None and int(goal) not in target.at:
            raise LearningError(
                f"the flat learner's goal {goal} is not one of the target's nodes {target.at}"
            )
        self.target = target
        self.goal = int(target.at[0] if goal is None else goal)
        self.layer = Layer(n_states, n_actions, cfg, level=0)
        self.layer.add_module(self.goal)
        self.fit: FitReport | None = None  # what the last fitted learn() did

    @staticmethod
    def goal_counts(target: State, tr: Transitions) -> np.ndarray:
        """(len(target.at),) how many transitions of ``tr`` end at each of the target's nodes."""
        if not target.at:
            raise LearningError(
                "the flat learner's target must be a known state (with a nearest node)"
            )
        return (
            tr.reached(np.asarray(target.at)).sum(axis=0)
            if len(tr)
            else np.zeros(len(target.at), int)
        )

    @staticmethod
    def best_goal(target: State, tr: Transitions, n_goal_states: int | None = None) -> int:
        """The target's node that most transitions of ``tr`` end at (ties: the first), of
        those below ``n_goal_states`` (the bottom layer's range block is no goal)."""
        counts = FlatQ.goal_counts(target, tr)
        if n_goal_states is not None:
            counts = np.where(np.asarray(target.at) < n_goal_states, counts, -1)
        return int(target.at[int(np.argmax(counts))])

    def learn(self, tr: Transitions) -> FitReport | None:
        """Learn from ``tr`` with the configured learner (fitted: from scratch over ``tr``)."""
        self.fit = self.layer.learn(tr)
        return self.fit

    def value(self, s: State) -> float:
        """Goal activation g at ``s`` (about gamma ** seconds to the target)."""
        return float(self.layer.activations(s)[0])

    def action(self, s: State) -> np.ndarray:
        """Greedy a* (dense over the representative actions)."""
        a: np.ndarray = self.layer.greedy(s)[0]
        return a

    def torques(self, s: State) -> tuple[float, float]:
        return torques_from_weights(self.action(s))
