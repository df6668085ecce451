"""The hierarchy: layers built bottom-up by self-distribution, and an explorer for upper layers.

Layer 0 learns from the bottom transitions (sensor grid x torque grid). Layer L's
representative states and actions are the modules of layer L-1 (paper 2.2.2, 2.2.4):
its state is the normalised pattern of their goal activations
(:func:`~controller.learning.contrib.pattern_state`), its action "activate lower module
j", and it learns from SMDP steps in which a lower module really ran its greedy policy
(:class:`Explorer`). Stacking stops when a layer holds one module.

Module indices of layer L-1 are the state/action indices of layer L, so changing a
layer invalidates the layers above it: :meth:`Hierarchy.build_layer` drops them.

Over 400 lines: :class:`Hierarchy` and its :class:`Explorer` share the layers' state
(module ids, goals, SMDP bookkeeping); apart, each would reach into the other.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from controller.learning.config import LearningConfig
from controller.learning.contrib import (
    N_ACTIONS,
    State,
    member,
    pattern_state,
    torques_from_weights,
)
from controller.learning.distribution import ModuleEvent, distribute
from controller.learning.errors import LearningError
from controller.learning.layer import Layer
from controller.learning.transitions import Transitions

log = logging.getLogger(__name__)


@dataclass
class BuildReport:
    """How building a layer went: events in order, the module count after every pass."""

    level: int
    events: list[ModuleEvent] = field(default_factory=list)
    counts: list[int] = field(
        default_factory=list
    )  # module count after each distribution step that changed it
    count_steps: list[int] = field(
        default_factory=list
    )  # (pass * N + transition) at each entry of counts
    passes: int = 0
    settled: bool = False
    n_modules: int = 0

    def kinds(self) -> dict[str, int]:
        out = {"add": 0, "move": 0, "delete": 0}
        for e in self.events:
            out[e.kind] += 1
        return out


class Hierarchy:
    """Layers of learning modules, bottom first, and the data each was learned from."""

    def __init__(
        self,
        cfg: LearningConfig | None = None,
        n_bottom_states: int | None = None,
        n_bottom_actions: int = N_ACTIONS,
    ) -> None:
        self.cfg = (cfg or LearningConfig()).validate()
        self.n_bottom_states = int(n_bottom_states or self.cfg.bottom.n_states)
        self.n_bottom_actions = int(n_bottom_actions)
        self.layers: list[Layer] = []
        self.data: list[Transitions] = []
        self._fitted: dict[int, Layer] = {}  # target_modules' cache: goal -> its module

    # ---- states and acting -----------------------------------------------------------
    def target_modules(self, target: State) -> dict[int, Layer]:
        """goal -> a one-module bottom layer, for each of ``target``'s nodes that no
        bottom module aims at, fitted from the stored bottom transitions with the bottom
        layer's settings (once per goal: kept on this object, not saved). Empty without
        stored transitions."""
        if not self.layers or not self.data or len(self.data[0]) == 0:
            return {}
        L0 = self.layers[0]
        out: dict[int, Layer] = {}
        for g in target.at:
            g = int(g)
            if g >= L0.n_goal_states or g in set(int(x) for x in L0.goals):
                continue
            if g not in self._fitted:
                m = Layer(L0.n_states, L0.n_actions, L0.cfg, 0, L0.n_goal_states)
                m.add_module(g)
                self._train(m, self.data[0], [0])
                self._fitted[g] = m
            out[g] = self._fitted[g]
        return out

    @property
    def n_bottom_goal_states(self) -> int:
        """Bottom states that may be a module's goal: the cameras' nodes, not the range
        block's (``[learning.bottom] omni_range``)."""
        rng = self.cfg.bottom.area()
        return self.n_bottom_states - (rng.nodes if rng is not None and not rng.product else 0)

    @property
    def top(self) -> int:
        return len(self.layers) - 1

    def states(self, bottom: State | None, upto: int | None = None) -> list[State | None]:
        """This situation's state at every layer 0..upto (None where it is unknown)."""
        upto = self.top if upto is None else upto
        out: list[State | None] = [bottom]
        for lv in range(1, upto + 1):
            below = out[-1]
            if below is None or self.layers[lv - 1].n_modules == 0:
                out.append(None)
                continue
            out.append(self.upper_state(lv, below))
        return out

    def upper_state(self, level: int, below: State) -> State | None:
        """Layer ``level``'s state from layer ``level-1``'s state."""
        lower = self.layers[level - 1]
        g = lower.activations(below)
        at: Iterable[int] = np.flatnonzero(member(lower.goals, below.at)) if below.at else []
        return pattern_state(g, at, self.cfg.upper.top_k, self.cfg.upper.activation_floor)

    def act(
        self, level: int, m: int, bottom: State | None
    ) -> tuple[np.ndarray, list[tuple[int, int]]]:
        """Run module ``m`` of ``level`` down to the bottom: (bottom a* (A0,), chain of (level, index)).

        Each module on the way picks the lower module its greedy a* weighs most (one
        module per layer is active). An unknown state on the way gives a* = 0 there.
        """
        states = self.states(bottom, level)
        chain = [(level, m)]
        lv = level
        while lv > 0:
            s = states[lv]
            if s is None:
                return np.zeros(self.n_bottom_actions), chain
            # Only lower modules applicable here (as when exploring) may be picked: the
            # greedy action of a blended state can be a module out of reach from here.
            a = self.layers[lv].greedy(s, self.applicable(lv, states[lv - 1]))[m]
            m = int(np.argmax(a))
            lv -= 1
            chain.append((lv, m))
        if states[0] is None:
            return np.zeros(self.n_bottom_actions), chain
        return self.layers[0].greedy(states[0])[m], chain

    def applicable(
        self, level: int, below: State | None, exclude_at_goal: bool = False
    ) -> np.ndarray:
        """(M_lower,) bool: the modules of layer ``level-1`` that layer ``level`` may activate here.

        Those whose activation here is at least ``upper.explore_min_g`` (they can reach
        their goal from here); if none, those with g > 0 (within their horizon); if
        none, all. ``exclude_at_goal`` leaves out the modules already at their goal.
        """
        lower = self.layers[level - 1]
        if below is None:
            return np.ones(lower.n_modules, dtype=bool)
        g = lower.activations(below)
        free = (
            ~member(lower.goals, below.at)
            if exclude_at_goal
            else np.ones(lower.n_modules, dtype=bool)
        )
        ok: np.ndarray
        for ok in ((g >= max(self.cfg.upper.explore_min_g, 1e-12)) & free, (g > 0) & free):
            if ok.any():
                return cast(np.ndarray, ok)
        return free if free.any() else np.ones(lower.n_modules, dtype=bool)

    # ---- building --------------------------------------------------------------------
    def new_layer(self, level: int) -> Layer:
        if level == 0:
            return Layer(
                self.n_bottom_states,
                self.n_bottom_actions,
                self.cfg.layer(0),
                0,
                self.n_bottom_goal_states,
            )
        n = self.layers[level - 1].n_modules
        return Layer(n, n, self.cfg.layer(level), level)

    def build_layer(
        self,
        level: int,
        tr: Transitions,
        *,
        max_passes: int = 5,
        seed: int | None = None,
        on_step: Callable[[int, int, int, int], None] | None = None,
    ) -> BuildReport:
        """(Re)build layer ``level`` from stored transitions by self-distribution.

        Sweeps the end states of ``tr`` in their recorded order, running steps (1)-(7) at
        each; every added or moved module is trained at once from all of ``tr`` (fitted
        learner) or by replaying ``tr`` online for that module alone (online learner).
        Repeats until a pass changes nothing (``settled``) or ``max_passes``. Layers
        above ``level`` are dropped (their states were this layer's modules).
        ``on_step(pass, n, N, modules)`` reports progress (n of the N end states done in
        this pass): every 64 end states, after each add or move (their refit is the slow
        part) and at the end of each pass.
        """
        if level > len(self.layers) or level < 0:
            raise LearningError(
                f"cannot build layer {level}: the hierarchy has {len(self.layers)} layers"
            )
        if level > 0 and self.layers[level - 1].n_modules < 2:
            raise LearningError(
                f"layer {level - 1} holds {self.layers[level - 1].n_modules} module(s): nothing to stack on"
            )
        if len(tr) == 0:
            raise LearningError(f"no transitions to build layer {level} from")
        del self.layers[level:]
        del self.data[level:]
        layer = self.new_layer(level)
        tr.check(layer.n_states, layer.n_actions)
        self.layers.append(layer)
        self.data.append(tr)
        rep = BuildReport(level)
        cfg = layer.cfg
        first = cfg.initial_goal if cfg.initial_goal >= 0 else _first_goal(tr)
        mid = layer.add_module(first)
        self._train(layer, tr, [0])
        rep.events.append(
            ModuleEvent(
                "add",
                level,
                mid,
                first,
                -1,
                [first],
                [1.0],
                [first],
                [0.0],
                0.0,
                cfg.theta_add,
                1,
                "first module, born where exploration starts",
                0,
            )
        )
        rep.counts.append(1)
        rep.count_steps.append(0)
        N = len(tr)
        for p in range(max_passes):
            changed = False
            G = layer.rep_activations()
            for n in range(N):
                if on_step is not None and n % 64 == 0:
                    on_step(p, n, N, layer.n_modules)
                ev = distribute(layer, tr.state(n, "s2"), step=p * N + n, G=G)
                if ev is None:
                    continue
                changed = True
                rep.events.append(ev)
                if ev.kind in ("add", "move"):
                    self._train(layer, tr, [layer.index_of(ev.module_id)])
                    if on_step is not None:
                        on_step(p, n + 1, N, layer.n_modules)
                G = layer.rep_activations()
                rep.counts.append(layer.n_modules)
                rep.count_steps.append(p * N + n)
            if on_step is not None:
                on_step(p, N, N, layer.n_modules)
            rep.passes = p + 1
            if not changed:
                rep.settled = True
                break
        rep.n_modules = layer.n_modules
        log.info(
            "layer %d built: %d modules after %d passes (%s), settled=%s",
            level,
            layer.n_modules,
            rep.passes,
            rep.kinds(),
            rep.settled,
        )
        return rep

    def _train(self, layer: Layer, tr: Transitions, modules: list[int]) -> None:
        if layer.cfg.learner == "fitted":
            layer.fit(tr, modules)
            return
        # online: replay the stored transitions for these modules alone, in order
        sub = Layer(layer.n_states, layer.n_actions, layer.cfg, layer.level, layer.n_goal_states)
        sub.Q = layer.Q[modules].copy()
        sub.goals = layer.goals[modules].copy()
        sub.ids = layer.ids[modules].copy()
        sub.n_updates = np.zeros(len(modules), dtype=np.int64)
        sub.update_online(tr)
        layer.Q[modules] = sub.Q
        layer.n_updates[modules] = sub.n_updates

    def extend_bottom(self, tr: Transitions) -> list[ModuleEvent]:
        """Live learning at the bottom: store ``tr``, learn from it, distribute at each end state.

        Fitted learner: modules changed by an event are refitted from all stored data,
        and the others are refitted once at the end. Online: every module learns from
        ``tr`` in order.
        """
        if not self.layers:
            rep = self.build_layer(0, tr, max_passes=1)
            return rep.events
        layer = self.layers[0]
        tr.check(layer.n_states, layer.n_actions)
        self.data[0] = self.data[0].concat(tr)
        events = []
        if layer.cfg.learner == "online":
            layer.update_online(tr)
        for n in range(len(tr)):
            ev = distribute(layer, tr.state(n, "s2"), step=n)
            if ev is None:
                continue
            events.append(ev)
            if ev.kind in ("add", "move"):
                self._train(layer, self.data[0], [layer.index_of(ev.module_id)])
        if layer.cfg.learner == "fitted":
            layer.fit(self.data[0])
        if events:
            del self.layers[1:]
            del self.data[1:]
        return events

    def needs_layer(self) -> bool:
        """True while the top layer holds more than one module (and max_layers allows)."""
        return not self.layers or (
            self.layers[-1].n_modules > 1 and len(self.layers) < self.cfg.upper.max_layers
        )

    def explorer(self, level: int | None = None, seed: int | None = None) -> Explorer:
        """An explorer that gathers experience for layer ``level`` (default: the next one)."""
        level = len(self.layers) if level is None else level
        return Explorer(self, level, self.cfg.seed + 1000 * level if seed is None else seed)


def _first_goal(tr: Transitions) -> int:
    s = tr.state(0, "s")
    at = [int(x) for x in tr.s2_at[0] if x >= 0]
    return int(s.idx[np.argmax(s.w)]) if not at else at[0]


@dataclass
class ExplorerStep:
    """What the explorer asks for this control step.

    ``lower_index`` / ``lower_id``: the lower module being run (None if the state is
    unknown); ``action``: the bottom a* (dense, length A0) and ``torques`` its
    normalised (left, right) torques; ``ended``: an exploration step ended on this call
    (``reason``: "reached", "stalled", "time", "unknown"), and ``transition`` is what
    it produced for the upper layer (None if it could not be formed).
    """

    lower_index: int | None
    lower_id: int | None
    action: np.ndarray
    torques: tuple[float, float]
    ended: bool = False
    reason: str = ""
    transition: tuple[State, tuple[np.ndarray, np.ndarray], State, float] | None = None


class Explorer:
    """Explores layer ``level`` by running random settled modules of layer ``level-1``.

    Call :meth:`step` every control step with the current bottom state and the
    duration (s) of the step just taken; it says which lower module to run and when
    its SMDP step ends (the lower module reached its goal, its activation has not risen
    for ``stall_s``, or ``step_max_s`` passed). The upper transitions gathered so far
    are :meth:`transitions`. Between steps it moves at random for up to
    ``interlude_max_s`` (``lower_index`` None, ``reason`` "interlude"), so that steps
    start anywhere.
    """

    def __init__(self, hierarchy: Hierarchy, level: int, seed: int = 0) -> None:
        if level < 1 or level > len(hierarchy.layers):
            raise LearningError(
                f"explorer: layer {level} needs layers 0..{level - 1} built "
                f"(the hierarchy has {len(hierarchy.layers)})"
            )
        if hierarchy.layers[level - 1].n_modules < 2:
            raise LearningError(f"explorer: layer {level - 1} holds fewer than 2 modules")
        self.h = hierarchy
        self.level = level
        self.rng = np.random.default_rng(seed)
        self.items: list[tuple[State, tuple[np.ndarray, np.ndarray], State, float]] = []
        self.n_steps = 0
        self.outcomes = {"reached": 0, "stalled": 0, "time": 0, "unknown": 0}
        self._active: int | None = None
        self._s0: State | None = None
        self._elapsed = 0.0
        self._best = -1.0
        self._since_best = 0.0
        self._interlude = 0.0  # s of random motion left before the next activation
        self._interlude_action = 0

    def transitions(self) -> Transitions:
        return Transitions.from_list(self.items)

    def step(self, bottom: State | None, dt: float) -> ExplorerStep:
        cfg = self.h.cfg.upper
        lower = self.h.layers[self.level - 1]
        states = self.h.states(bottom, self.level)
        below, here = states[self.level - 1], states[self.level]
        ended, reason, made = False, "", None
        if self._active is not None:
            self._elapsed += float(dt)
            m = self._active
            g = -1.0 if below is None else float(lower.activations(below)[m])
            if below is None or here is None:
                reason = "unknown"
            elif lower.goals[m] in below.at:
                reason = "reached"
            elif g > self._best + 1e-9:
                self._best, self._since_best = g, 0.0
            else:
                self._since_best += float(dt)
            if not reason and self._since_best >= cfg.stall_s:
                reason = "stalled"
            if not reason and self._elapsed >= cfg.step_max_s:
                reason = "time"
            if reason:
                ended = True
                self.outcomes[reason] += 1
                if here is not None and self._s0 is not None:
                    made = (self._s0, (np.array([m]), np.array([1.0])), here, self._elapsed)
                    self.items.append(made)
                self._active = None
        if ended and cfg.interlude_max_s > 0:
            self._interlude = float(self.rng.uniform(0.0, cfg.interlude_max_s))
            self._interlude_action = int(self.rng.integers(self.h.n_bottom_actions))
        elif self._active is None and self._interlude > 0:
            self._interlude -= float(dt)
        if self._active is None and self._interlude > 0:
            a = np.zeros(self.h.n_bottom_actions)
            a[self._interlude_action] = 1.0
            self.n_steps += 1
            return ExplorerStep(
                None,
                None,
                a,
                torques_from_weights(a) if len(a) == N_ACTIONS else (0.0, 0.0),
                ended,
                reason or "interlude",
                made,
            )
        if self._active is None:
            if here is None or below is None:
                return ExplorerStep(
                    None, None, np.zeros(self.h.n_bottom_actions), (0.0, 0.0), ended, reason, made
                )
            g_all = lower.activations(below)
            cand = np.flatnonzero(self.h.applicable(self.level, below, exclude_at_goal=True))
            self._active = int(self.rng.choice(cand))
            self._s0, self._elapsed = here, 0.0
            self._best, self._since_best = float(g_all[self._active]), 0.0
        a, _ = self.h.act(self.level - 1, self._active, bottom)
        self.n_steps += 1
        return ExplorerStep(
            self._active,
            int(lower.ids[self._active]),
            a,
            torques_from_weights(a) if len(a) == N_ACTIONS else (0.0, 0.0),
            ended,
            reason,
            made,
        )
