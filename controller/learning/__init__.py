"""Multi-layered continuous Q-learning (Takahashi & Asada), pure numpy.

Runs on logged data, in tests and inside a peer alike: it imports no middleware,
simulator, vision or CAN code. See ``docs/learning.md`` for the method as built.
"""

from controller.learning.config import (
    BottomConfig,
    LayerConfig,
    LearningConfig,
    StrategyConfig,
    UpperConfig,
)
from controller.learning.contrib import (
    REP_TORQUES,
    State,
    bottom_state,
    grid_weights,
    nearest_node,
    pattern_state,
    torque_weights,
    torques_from_weights,
)
from controller.learning.distribution import ModuleEvent, distribute
from controller.learning.errors import HierarchyFileError, LearningConfigError, LearningError
from controller.learning.flat import FlatQ
from controller.learning.hierarchy import BuildReport, Explorer, ExplorerStep, Hierarchy
from controller.learning.layer import FitReport, Layer
from controller.learning.store import load, save
from controller.learning.strategy import Decision, LayerDecision, TaskStrategy
from controller.learning.transitions import (
    FeatureFrame,
    Transitions,
    bottom_transitions,
    cut,
    frames_to_transitions,
)

__all__ = [
    "REP_TORQUES",
    "BottomConfig",
    "BuildReport",
    "Decision",
    "Explorer",
    "ExplorerStep",
    "FeatureFrame",
    "FitReport",
    "FlatQ",
    "Hierarchy",
    "HierarchyFileError",
    "Layer",
    "LayerConfig",
    "LayerDecision",
    "LearningConfig",
    "LearningConfigError",
    "LearningError",
    "ModuleEvent",
    "State",
    "StrategyConfig",
    "TaskStrategy",
    "Transitions",
    "UpperConfig",
    "bottom_state",
    "cut",
    "distribute",
    "bottom_transitions",
    "frames_to_transitions",
    "grid_weights",
    "load",
    "nearest_node",
    "pattern_state",
    "save",
    "torque_weights",
    "torques_from_weights",
]
