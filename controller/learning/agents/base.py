"""What every agent returns, and the layers' activation records it reports."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from controller.learning.config import BottomConfig
from controller.learning.contrib import State
from controller.learning.hierarchy import Hierarchy
from controller.learning.transitions import Transitions

#: camera name -> the goal's centroid (u, v) in [0, 1], or None where not seen
Views = dict[str, tuple[float, float] | None]


@dataclass
class LayerRecord:
    """One built layer at this step: the goal activation of each module, the module
    running (its id, -1: none), its Q (NaN: none) and the module aimed at (-1)."""

    layer: int
    goal_activation: list[float]
    active_module: int = -1
    q_active: float = math.nan
    target_module: int = -1


@dataclass
class AgentEvent:
    """A change worth a ``learner/events`` message (``detail`` becomes its JSON)."""

    kind: str
    tick: int
    detail: dict[str, Any]
    layer: int = 0
    module: int = -1
    state: int = -1


@dataclass
class Step:
    """An agent's answer to one tick: normalised torques in [-1, 1], the command's
    ``source`` tag, each built layer's record and the events of this step."""

    left: float
    right: float
    source: str
    layers: list[LayerRecord]
    events: list[AgentEvent] = field(default_factory=list)


class Agent(Protocol):
    """A learner mode: ``act`` every tick, ``finish`` once at the end of the phase."""

    def act(self, tick: int, views: Views) -> Step: ...

    def finish(self) -> tuple[dict[str, Any], Transitions | None]:
        """Figures for the phase's summary, and the transitions gathered (None: none)."""
        ...


def layer_records(
    h: Hierarchy, bottom: State | None, active: dict[int, tuple[int, int]]
) -> list[LayerRecord]:
    """Every built layer's goal activations at ``bottom``; ``active``: level ->
    (module index, target index) of the modules running."""
    if not h.layers:
        return []
    states = h.states(bottom)
    out = []
    for lv, L in enumerate(h.layers):
        s = states[lv]
        g = L.activations(s) if s is not None else np.zeros(L.n_modules)
        m = active.get(lv, (-1, -1))[0]
        q = float(L.max_q(s)[m]) if (s is not None and m >= 0) else math.nan
        out.append(
            LayerRecord(
                layer=lv,
                goal_activation=[float(x) for x in g],
                active_module=int(L.ids[m]) if m >= 0 else -1,
                q_active=q,
                target_module=-1,
            )
        )
    return out


class BaseAgent:
    """The hierarchy and the bottom layer's view of the cameras, shared by the agents."""

    def __init__(self, h: Hierarchy, bottom: BottomConfig) -> None:
        self.h = h
        self.cams = bottom.cameras
        self.grid_n = bottom.grid_n
        self.bottom_cfg = bottom

    def bottom(self, views: Views) -> State | None:
        """The bottom layer's state for these views (None: no camera sees the goal)."""
        return self.bottom_cfg.state(views)

    def records(self, bottom: State | None) -> list[LayerRecord]:
        return layer_records(self.h, bottom, {})

    def finish(self) -> tuple[dict[str, Any], Transitions | None]:
        return {}, None
