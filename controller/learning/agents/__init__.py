"""The learner's modes as agents: each answers one control step with ``act``.

An agent gets the tick and what the cameras see of the goal (camera -> (u, v) in
[0, 1], or None) and returns a :class:`Step`: the normalised wheel torques, the
command's ``source`` tag, every built layer's activation record and the events the
step produced. The learner peer only wires them to the bus; tests drive them in
process. Numpy only, like the rest of :mod:`controller.learning`.

- :class:`RandomExplorer` (``explore --level 0``): :class:`RandomHold` torques, the
  frames kept and cut into bottom-layer transitions at the end.
- :class:`BottomRefiner` (``refine``): random settled bottom modules run their greedy
  policies once layer 0 is built; the frames kept and cut into more bottom transitions.
- :class:`LayerExplorer` (``explore --level L``, L >= 1): random settled modules of
  layer L-1 run down to the torques; the upper transitions are kept.
- :class:`TaskAgent` (``task``): the strategy of paper 2.2.5 towards a target state,
  judged reached on the target's features.
- :class:`Idle` (``build``): zero torques, the activations still reported.

:func:`build_layer` builds a layer from stored transitions and says what happened,
before any of them runs.
"""

from controller.learning.agents.base import Agent, AgentEvent, LayerRecord, Step, layer_records
from controller.learning.agents.build import LayerBuild, build_layer
from controller.learning.agents.explore import (
    BottomRefiner,
    Idle,
    LayerExplorer,
    RandomExplorer,
    RandomHold,
)
from controller.learning.agents.task import TaskAgent

__all__ = [
    "Agent",
    "AgentEvent",
    "BottomRefiner",
    "Idle",
    "LayerBuild",
    "LayerExplorer",
    "LayerRecord",
    "RandomExplorer",
    "RandomHold",
    "Step",
    "TaskAgent",
    "build_layer",
    "layer_records",
]
