"""The exploring agents: random torques (layer 0's experience) and random settled
modules of the layer below (an upper layer's experience), and the idle one."""

from __future__ import annotations

from typing import Any

import numpy as np

from controller.learning.agents.base import AgentEvent, BaseAgent, Step, Views, layer_records
from controller.learning.config import BottomConfig
from controller.learning.contrib import REP_TORQUES, State
from controller.learning.errors import LearningError
from controller.learning.hierarchy import Hierarchy
from controller.learning.transitions import FeatureFrame, Transitions, bottom_transitions

#: how RandomHold draws its torques (``[explorer] torques``)
TORQUE_DRAWS = ("uniform", "grid", "wander")


class RandomHold:
    """Random torques, each held for a uniform [min, max] seconds (the paper's "moved
    at random"): ``torques="uniform"`` draws them uniform in [-1, 1]^2, ``"grid"`` one of
    the nine representative actions (ALGORITHM.md 2) with equal chance, ``"wander"``
    mostly driving on with a small turn (:meth:`_wander`). Seeded: the same seed gives
    the same torques."""

    def __init__(
        self,
        seed: int,
        period_s: float,
        hold_min_s: float,
        hold_max_s: float,
        torques: str = "uniform",
    ) -> None:
        if not 0 < hold_min_s <= hold_max_s:
            raise ValueError(f"need 0 < hold_min_s <= hold_max_s, got {hold_min_s}, {hold_max_s}")
        if torques not in TORQUE_DRAWS:
            raise ValueError(f"torques must be one of {', '.join(TORQUE_DRAWS)}, got {torques!r}")
        self.torques = torques
        self.rng = np.random.default_rng(seed)
        self.period_s = period_s
        self.hold = (hold_min_s, hold_max_s)
        self.until_tick = -1
        self.action = (0.0, 0.0)
        self._max_hold_ticks = max(1, round(hold_max_s / period_s))

    def _wander(self) -> tuple[float, float]:
        """A wheeled robot's wander: mostly on (forward speed v, a small turn w), now and
        then a turn on the spot or a reverse, each random; no goal in it."""
        r = self.rng.random()
        if r < 0.25:  # turn on the spot, either way
            t = self.rng.uniform(0.5, 1.0) * self.rng.choice((-1.0, 1.0))
            return float(-t), float(t)
        v = self.rng.uniform(0.4, 1.0) * (-1.0 if r < 0.35 else 1.0)
        w = self.rng.uniform(-0.25, 0.25)
        return float(np.clip(v - w, -1, 1)), float(np.clip(v + w, -1, 1))

    def act(self, tick: int) -> tuple[float, float]:
        """The normalised (left, right) torques for ``tick``."""
        # A tick far before the hold's end (a vision message with a far-future tick,
        # replayed or hostile, or a restarted hal) must not pin this action for ever:
        # draw again, as at the end of a hold. Ticks that count up never do this.
        if tick >= self.until_tick or self.until_tick - tick > self._max_hold_ticks:
            if self.torques == "grid":
                left, right = REP_TORQUES[self.rng.integers(len(REP_TORQUES))]
            elif self.torques == "wander":
                left, right = self._wander()
            else:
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


class BottomRefiner(BaseAgent):
    """``refine``: directed exploration of the bottom layer after it is built (issue 12,
    docs/evaluation.md "Every seed").

    :class:`~controller.learning.Explorer` over layer 0 runs random settled bottom
    modules one after another, as an upper layer's exploration does. The action is one
    representative action (not the greedy blend), chosen by the running module's Q
    where the hold starts plus a bonus for actions the data has tried little from that
    node, ``bonus / sqrt(1 + n(node, action))`` (n: the stored transitions that start
    there with that main action, and the choices made here; between modules the bonus
    alone), and held for a uniform [``hold_min_s``, ``hold_max_s``] s whatever the nodes
    and modules do meanwhile, as the random explorer holds its torques. Where the random
    motion left the actions' values a coin toss set by a handful of transitions (the far
    goal straight ahead: every action's Q within 0.02, one transition of full forward),
    the little-tried action is driven for seconds (a turn's momentum first carries the
    goal off the node, so holding until the node changes drives nowhere) and its outcome
    becomes data. Every frame is kept, as :class:`RandomExplorer` keeps them;
    :meth:`finish` returns the layer's stored transitions and the new ones, the data the
    layer is rebuilt from.
    """

    def __init__(
        self,
        h: Hierarchy,
        bottom: BottomConfig,
        period_s: float,
        seed: int | None = None,
        bonus: float = 0.1,
        hold_max_s: float = 6.0,
        hold_min_s: float = 0.3,
    ) -> None:
        if not h.layers:
            raise LearningError("refine needs layer 0 built (build it first)")
        super().__init__(h, bottom)
        self.period_s = period_s
        self.bonus = float(bonus)
        if not 0 < hold_min_s <= hold_max_s:
            raise ValueError(f"need 0 < hold_min_s <= hold_max_s, got {hold_min_s}, {hold_max_s}")
        self.hold_min_s, self.hold_max_s = float(hold_min_s), float(hold_max_s)
        # seeded like the explorer (None: from the hierarchy's seed): the same run again
        self.rng = np.random.default_rng((h.cfg.seed + 1000 if seed is None else seed) + 1)
        self.explorer = h.explorer(1, seed)
        self.frames: list[FeatureFrame] = []
        L = h.layers[0]
        self.counts = np.zeros((L.n_states, L.n_actions))
        if h.data and len(h.data[0]):
            tr = h.data[0]
            rows = np.arange(len(tr))
            node = tr.s_idx[rows, tr.s_w.argmax(axis=1)]
            act = tr.a_idx[rows, tr.a_w.argmax(axis=1)]
            np.add.at(self.counts, (node, act), 1.0)
        self._held: tuple[tuple[int, ...], int | None, int] | None = None  # key, module, action
        self._held_s = 0.0

    def act(self, tick: int, views: Views) -> Step:
        bottom = self.bottom(views)
        st = self.explorer.step(bottom, self.period_s)
        left, right = st.torques
        m = st.lower_index
        if bottom is not None:
            # the choice holds while the node lasts, whichever module runs (a module
            # that stalls on a long straight drive must not cut the drive short)
            held = self._held
            self._held_s -= self.period_s
            if held is None or self._held_s <= 0:
                held = (bottom.key, m, self._choose(m, bottom))
                self._held = held
                self._held_s = float(self.rng.uniform(self.hold_min_s, self.hold_max_s))
            left, right = (float(x) for x in REP_TORQUES[held[2]])
        else:
            self._held = None
        self.frames.append(FeatureFrame(views, (left, right), self.period_s))
        active = {0: (m, -1)} if m is not None else {}
        return Step(left, right, "refine0", layer_records(self.h, bottom, active))

    def _choose(self, m: int | None, s: State) -> int:
        """Module ``m``'s action at ``s``: Q plus the bonus for actions little tried here
        (between modules, ``m`` None: the bonus alone, the least tried)."""
        L = self.h.layers[0]
        q = s.w @ L.Q[m, s.idx, :] if m is not None else np.zeros(L.n_actions)
        node = int(s.idx[np.argmax(s.w)])
        score = q + self.bonus / np.sqrt(1.0 + self.counts[node])
        a = int(np.argmax(score))
        self.counts[node, a] += 1.0
        return a

    def finish(self) -> tuple[dict[str, Any], Transitions | None]:
        new = bottom_transitions(self.frames, self.bottom_cfg)
        old = self.h.data[0] if self.h.data else Transitions.empty()
        figures = {
            "frames": len(self.frames),
            "transitions": len(new),
            "transitions_before": len(old),
            "outcomes": dict(self.explorer.outcomes),
        }
        return figures, old.concat(new)


class LayerExplorer(BaseAgent):
    """``explore --level L`` (L >= 1): :class:`~controller.learning.Explorer` runs random
    settled modules of layer L-1 (ALGORITHM.md 5); each step's ``period_s`` is the
    duration of the step just taken; ``seed`` draws the modules (None: from the
    hierarchy's seed, so give each run of several its own). Its events make the log the experience: an
    ``explore_start`` on the first tick (the layers below, :func:`lower_layers`) and an
    ``explore_step`` per upper transition (:func:`step_detail`), which ``strata train
    --log`` reads back."""

    def __init__(
        self,
        h: Hierarchy,
        bottom: BottomConfig,
        level: int,
        period_s: float,
        seed: int | None = None,
    ) -> None:
        if level != len(h.layers):
            raise LearningError(
                f"explore --level {level} needs layers 0..{level - 1} "
                f"built; the hierarchy has {len(h.layers)}"
            )
        super().__init__(h, bottom)
        self.level = level
        self.period_s = period_s
        self.explorer = h.explorer(level, seed)  # None: the hierarchy's seed, as before
        self.started = False

    def act(self, tick: int, views: Views) -> Step:
        bottom = self.bottom(views)
        # an ended step's transition stays in the explorer; its outcome is counted there
        st = self.explorer.step(bottom, self.period_s)
        active: dict[int, tuple[int, int]] = {}
        if st.lower_index is not None:
            _, chain = self.h.act(self.level - 1, st.lower_index, bottom)
            active = {lv: (m, -1) for lv, m in chain}
        recs = layer_records(self.h, bottom, active)
        events = []
        if not self.started:  # on the first tick, when every peer (the recorder too) is up
            self.started = True
            events.append(AgentEvent("explore_start", tick, self.start_detail(), self.level))
        if st.transition is not None:  # the log keeps it: strata train --log rebuilds the layer
            events.append(AgentEvent("explore_step", tick, step_detail(st.transition), self.level))
        return Step(st.torques[0], st.torques[1], f"explore{self.level}", recs, events)

    def start_detail(self) -> dict[str, Any]:
        """The layer explored and the layers below it (module ids and goals), for the
        ``explore_start`` event: the experience is valid only over these lower layers."""
        return {"level": self.level, "lower": lower_layers(self.h, self.level)}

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


def lower_layers(h: Hierarchy, level: int) -> list[dict[str, list[int]]]:
    """Layers ``0..level-1`` of ``h`` as their module ids and goals."""
    return [
        {"ids": [int(x) for x in L.ids], "goals": [int(x) for x in L.goals]}
        for L in h.layers[:level]
    ]


def _state(s: State) -> dict[str, Any]:
    return {"idx": [int(x) for x in s.idx], "w": [float(x) for x in s.w], "at": list(s.at)}


def step_detail(tr: tuple[State, tuple[np.ndarray, np.ndarray], State, float]) -> dict[str, Any]:
    """An upper transition (s, (action indices, weights), s', dt in s) as JSON-able lists."""
    s0, (a_idx, a_w), s1, dt = tr
    return {
        "s0": _state(s0),
        "a_idx": [int(x) for x in a_idx],
        "a_w": [float(x) for x in a_w],
        "s1": _state(s1),
        "dt": float(dt),
    }


def step_from_detail(
    d: dict[str, Any],
) -> tuple[State, tuple[np.ndarray, np.ndarray], State, float]:
    """The inverse of :func:`step_detail` (KeyError, TypeError or ValueError if malformed)."""

    def state(x: dict[str, Any]) -> State:
        return State(
            np.asarray(x["idx"], dtype=np.int64),
            np.asarray(x["w"], dtype=np.float64),
            tuple(int(i) for i in x["at"]),
        )

    a = (np.asarray(d["a_idx"], dtype=np.int64), np.asarray(d["a_w"], dtype=np.float64))
    return state(d["s0"]), a, state(d["s1"]), float(d["dt"])
