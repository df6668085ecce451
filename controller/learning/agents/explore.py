"""The exploring agents: random torques (layer 0's experience) and random settled
modules of the layer below (an upper layer's experience), and the idle one."""

from __future__ import annotations

from typing import Any

import numpy as np

from controller.learning.agents.base import BaseAgent, Step, Views, layer_records
from controller.learning.config import BottomConfig
from controller.learning.errors import LearningError
from controller.learning.hierarchy import Hierarchy
from controller.learning.transitions import FeatureFrame, Transitions, bottom_transitions


class RandomHold:
    """Uniform torques in [-1, 1]^2, each held for a uniform [min, max] seconds (the
    paper's "moved at random"). Seeded: the same seed gives the same torques."""

    def __init__(self, seed: int, period_s: float, hold_min_s: float, hold_max_s: float) -> None:
        if not 0 < hold_min_s <= hold_max_s:
            raise ValueError(f"need 0 < hold_min_s <= hold_max_s, got {hold_min_s}, {hold_max_s}")
        self.rng = np.random.default_rng(seed)
        self.period_s = period_s
        self.hold = (hold_min_s, hold_max_s)
        self.until_tick = -1
        self.action = (0.0, 0.0)
        self._max_hold_ticks = max(1, round(hold_max_s / period_s))

    def act(self, tick: int) -> tuple[float, float]:
        """The normalised (left, right) torques for ``tick``."""
        # A tick far before the hold's end (a vision message with a far-future tick,
        # replayed or hostile, or a restarted hal) must not pin this action for ever:
        # draw again, as at the end of a hold. Ticks that count up never do this.
        if tick >= self.until_tick or self.until_tick - tick > self._max_hold_ticks:
            left, right = self.rng.uniform(-1.0, 1.0, size=2)
            self.action = (float(left), float(right))
            ticks = max(1, round(self.rng.uniform(*self.hold) / self.period_s))
            self.until_tick = tick + ticks
        return self.action


class RandomExplorer(BaseAgent):
    """``explore --level 0``: :class:`RandomHold` torques; every frame is kept (views,
    torques, ``period_s``) and cut into bottom-layer transitions by :meth:`finish`."""

    def __init__(
        self, h: Hierarchy, bottom: BottomConfig, hold: RandomHold, period_s: float
    ) -> None:
        super().__init__(h, bottom)
        self.bottom_cfg = bottom
        self.hold = hold
        self.period_s = period_s
        self.frames: list[FeatureFrame] = []

    def act(self, tick: int, views: Views) -> Step:
        bottom = self.bottom(views)
        left, right = self.hold.act(tick)
        self.frames.append(FeatureFrame(views, (left, right), self.period_s))
        return Step(left, right, "explore0", self.records(bottom))

    def finish(self) -> tuple[dict[str, Any], Transitions | None]:
        tr = bottom_transitions(self.frames, self.bottom_cfg)
        visible = sum(1 for f in self.frames if any(v is not None for v in f.views.values()))
        return {"frames": len(self.frames), "transitions": len(tr), "visible": visible}, tr


class LayerExplorer(BaseAgent):
    """``explore --level L`` (L >= 1): :class:`~controller.learning.Explorer` runs random
    settled modules of layer L-1 (ALGORITHM.md 5); each step's ``period_s`` is the
    duration of the step just taken."""

    def __init__(self, h: Hierarchy, bottom: BottomConfig, level: int, period_s: float) -> None:
        if level != len(h.layers):
            raise LearningError(
                f"explore --level {level} needs layers 0..{level - 1} "
                f"built; the hierarchy has {len(h.layers)}"
            )
        super().__init__(h, bottom)
        self.level = level
        self.period_s = period_s
        self.explorer = h.explorer(level)

    def act(self, tick: int, views: Views) -> Step:
        bottom = self.bottom(views)
        # an ended step's transition stays in the explorer; its outcome is counted there
        st = self.explorer.step(bottom, self.period_s)
        active: dict[int, tuple[int, int]] = {}
        if st.lower_index is not None:
            _, chain = self.h.act(self.level - 1, st.lower_index, bottom)
            active = {lv: (m, -1) for lv, m in chain}
        recs = layer_records(self.h, bottom, active)
        return Step(st.torques[0], st.torques[1], f"explore{self.level}", recs)

    def finish(self) -> tuple[dict[str, Any], Transitions | None]:
        tr = self.explorer.transitions()
        return {"transitions": len(tr), "outcomes": dict(self.explorer.outcomes)}, tr


class Idle(BaseAgent):
    """No motion (``build``: the phase holds the build's events); ``source`` tags the
    commands."""

    def __init__(self, h: Hierarchy, bottom: BottomConfig, source: str) -> None:
        super().__init__(h, bottom)
        self.source = source

    def act(self, tick: int, views: Views) -> Step:
        return Step(0.0, 0.0, self.source, self.records(self.bottom(views)))
