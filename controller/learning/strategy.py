"""The task strategy (paper 2.2.5): climb to the lowest layer that can reach the target, run it down.

Every control step, from scratch: module_g^0 is the bottom module whose goal is
nearest the target (the largest goal activation at the target state, i.e. the
shortest learned time). If its max Q here is at least theta_Q it is activated;
otherwise the target at layer 1 is module_g^0's representative state, module_g^1 the
layer-1 module nearest it, tested the same way at layer 1's state, and so on. The
chosen module runs its greedy policy down to the torques, one active module per
layer. Because this is re-decided every step, control passes down as soon as a lower
module nearest the target can reach it. Each step returns a :class:`Decision` that
holds everything a figure needs.

One refinement of the paper's rule: a target state has one nearest node per camera
that sees the goal, so several bottom modules can have their goal at the target
(g = 1 for each). The one whose value covers most of the state space (mean max Q over
the representative states) is module_g^0 and leads the climb; once the robot is at
some of these goals but not all, the module of a missing one (highest max Q here)
finishes the approach. On the demo's hierarchy this took the targets 1.5 and 2 m in
front of the goal from 0/12 to 9/12 and 11/12 (docs/evaluation.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controller.learning.contrib import N_ACTIONS, State, member, torques_from_weights
from controller.learning.errors import LearningError
from controller.learning.hierarchy import Hierarchy


@dataclass
class LayerDecision:
    """One layer's part of a decision.

    ``candidate_*``: the module of this layer nearest the (layer's) target;
    ``candidate_q``: its max Q at the current state (NaN if the state is unknown);
    ``can``: candidate_q >= theta_q and (with ``require_progress``) ``progress``; ``active_*``: the module
    of this layer that runs this step (None above the layer the strategy chose);
    ``activations``: g of every module of this layer at the current state.
    """

    level: int
    candidate_index: int | None
    candidate_id: int | None
    candidate_q: float
    theta_q: float
    can: bool
    active_index: int | None = None
    active_id: int | None = None
    activations: np.ndarray = field(default_factory=lambda: np.zeros(0))
    considered: bool = True  # False: the strategy stopped climbing below this layer
    progress: bool = (
        False  # its g at the target exceeds its g here (or did, since it was last at its goal)
    )
    target_g: float = math.nan  # the candidate's g at this layer's target state
    at_goal: bool = False  # the robot is at the candidate's goal (climbing stops there)

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["activations"] = [float(x) for x in self.activations]
        return d


@dataclass
class Decision:
    """What the strategy did this step: torques, the chosen layer, each layer's part, why."""

    torques: tuple[float, float]
    action: np.ndarray
    chosen_level: int | None
    layers: list[LayerDecision]
    reason: str
    at_target: bool = False

    def active(self) -> list[int | None]:
        """Active module id per layer (None where no module of that layer runs)."""
        return [ld.active_id for ld in self.layers]

    def to_dict(self) -> dict[str, Any]:
        return {
            "torques": list(self.torques),
            "action": [float(x) for x in self.action],
            "chosen_level": self.chosen_level,
            "reason": self.reason,
            "at_target": self.at_target,
            "layers": [ld.to_dict() for ld in self.layers],
        }


class TaskStrategy:
    """Reach ``target`` (a bottom-layer state recorded at the target pose) with ``hierarchy``.

    ``max_level`` limits the climb (0: a bottom-only strategy, which runs module_g^0
    whatever its Q, as the baseline of the climb).

    ``commit_steps`` > 0: an upper layer's choice is an SMDP action, as when the layer
    explored. When layer L >= 1 is chosen, the layer L-1 module it activates keeps
    control until that module is at its goal, its state is unknown, the bottom layer's
    candidate can reach the target, or ``commit_steps`` steps have passed. Without it
    (0) every step decides afresh, and the upper layers' states, which change as the
    robot turns, hand control between layers every few steps (docs/evaluation.md,
    "The climb").
    """

    def __init__(
        self,
        hierarchy: Hierarchy,
        target: State,
        *,
        theta_q: float | None = None,
        max_level: int | None = None,
        commit_steps: int = 0,
    ) -> None:
        if not hierarchy.layers or hierarchy.layers[0].n_modules == 0:
            raise LearningError("the task strategy needs a hierarchy with a bottom layer")
        if (
            target.idx.size == 0
            or target.idx.max() >= hierarchy.layers[0].n_states
            or target.idx.min() < 0
        ):
            raise LearningError("the target is not a state of the bottom layer")
        self.h = hierarchy
        self.target = target
        self.theta_q = hierarchy.cfg.strategy.theta_q if theta_q is None else float(theta_q)
        self.max_level = hierarchy.top if max_level is None else min(int(max_level), hierarchy.top)
        # The candidates depend only on the target and the hierarchy: compute them once.
        self.require_progress = hierarchy.cfg.strategy.require_progress
        self.commit_steps = int(commit_steps)
        # the committed upper choice: (layer L, its module, the layer L-1 module, steps left)
        self._commit: tuple[int, int, int, int] | None = None
        self._committed = [False] * (self.max_level + 1)
        self._ceiling = (
            self.max_level
        )  # the highest layer still asked (lowers as control passes down)
        self.candidates: list[int] = []
        self.target_g: list[float] = []  # each candidate's activation at its layer's target
        L0 = hierarchy.layers[0]
        g0 = L0.activations(target)
        # Several bottom modules can be at the target, one per camera's node (g = 1 for
        # each): the one whose value covers most of the state space leads, since a module
        # learned from few transitions covers little (docs/evaluation.md, "The strategy
        # refinement"); the others finish the approach (decide()).
        at_target = np.flatnonzero(member(L0.goals, target.at))
        self.finishers: list[int] = []
        if at_target.size >= 2:
            reach = np.nan_to_num(L0.Q[at_target].max(axis=2)).mean(axis=1)
            cand = int(at_target[int(np.argmax(reach))])
            self.finishers = [int(m) for m in at_target if m != cand]
        else:
            cand = int(np.argmax(g0))
        self.candidates.append(cand)
        self.target_g.append(float(g0[cand]))
        #: goal -> a module fitted now for a target node no bottom module aims at
        self.fitted = hierarchy.target_modules(target) if hierarchy.cfg.strategy.fit_missing else {}
        self._finishing: int | None = None  # the fitted module finishing the approach
        for lv in range(1, self.max_level + 1):
            # layer lv's target: the representative state of the candidate below
            G = hierarchy.layers[lv].rep_activations()
            below = cand
            cand = int(np.argmax(G[:, below]))
            self.candidates.append(cand)
            self.target_g.append(float(G[cand, below]))

    def at_target(self, bottom: State | None) -> bool:
        """At the target: the bottom state is at one of the target's nearest nodes."""
        return bottom is not None and bool(set(bottom.at) & set(self.target.at))

    def decide(self, bottom: State | None) -> Decision:
        h = self.h
        states = h.states(bottom, self.max_level)
        layers: list[LayerDecision] = []
        chosen = None
        stop_at = None  # a layer whose candidate is at its goal: climbing above it is pointless
        top = self._ceiling if self.require_progress else self.max_level
        q0 = np.zeros(0)  # every bottom module's max Q here (set when layer 0 is looked at)
        for lv in range(top + 1):
            layer, cand, s = h.layers[lv], self.candidates[lv], states[lv]
            at_goal = False
            if s is None:
                q, g, can, progress = math.nan, np.zeros(layer.n_modules), False, False
            else:
                g = layer.activations(s)
                mq = layer.max_q(s)
                if lv == 0:
                    q0 = mq  # the finishers' choice below needs every bottom module's
                q = float(mq[cand])
                at_goal = int(layer.goals[cand]) in s.at
                # Running the candidate brings us nearer the target only if the target is
                # nearer its goal than we are now (at its goal: g = 1, nothing left to do).
                # Once it made progress it keeps its claim until it is at its goal: on the
                # way its g here can exceed its g at the target (the target lies beyond its
                # goal), and dropping it then makes the climb oscillate.
                progress = bool(self.target_g[lv] > g[cand])
                if at_goal:
                    self._committed[lv] = False
                elif progress:
                    self._committed[lv] = True
                progress = (progress or self._committed[lv]) and not at_goal
                can = q >= self.theta_q and (progress or not self.require_progress)
            layers.append(
                LayerDecision(
                    lv,
                    cand,
                    int(layer.ids[cand]),
                    q,
                    self.theta_q,
                    can,
                    activations=g,
                    progress=progress,
                    target_g=float(self.target_g[lv]),
                    at_goal=at_goal,
                )
            )
            if can:
                chosen = lv
                break
            if at_goal and self.require_progress:
                stop_at = lv
                break
        for lv in range(len(layers), h.top + 1):
            layers.append(
                LayerDecision(lv, None, None, math.nan, self.theta_q, False, considered=False)
            )
        tried = [ld for ld in layers if ld.considered]
        if (
            chosen is None
            and top < self.max_level
            and not any(ld.candidate_q > 0 and ld.level != stop_at for ld in tried)
        ):
            # below the ceiling nothing knows this situation (pushed away?): climb afresh
            self._ceiling = self.max_level
            return self.decide(bottom)
        if chosen is not None:
            reason = (
                f"layer {chosen}'s candidate can reach the target (max Q "
                f"{layers[chosen].candidate_q:.3f} >= theta_Q {self.theta_q})"
            )
            if chosen > 0:
                reason += f"; the layers below cannot: climbed to {chosen}"
        elif stop_at == 0:
            chosen = 0
            reason = (
                "at the goal of the bottom module nearest the target: as near as the modules get"
            )
        else:
            # No layer can: run the lowest candidate that has at least experienced this
            # situation (Q > 0: within its horizon) and would make progress; else the one
            # below the layer whose goal we are at (control passes down); else the top tried.
            known = [
                ld.level
                for ld in tried
                if ld.level != stop_at
                and ld.candidate_q > 0
                and (ld.progress or not self.require_progress)
            ]
            if known:
                chosen = known[0]
                reason = (
                    f"no layer can (max Q < theta_Q {self.theta_q}); layer {chosen}'s candidate "
                    f"knows this situation (max Q {layers[chosen].candidate_q:.3f} > 0) and runs"
                )
            elif stop_at is not None:
                chosen = stop_at - 1
                reason = (
                    f"at the goal of layer {stop_at}'s candidate: control passes down to "
                    f"layer {chosen}'s candidate"
                )
            elif states[tried[-1].level] is not None:
                chosen = tried[-1].level
                reason = (
                    f"no layer can or knows this situation: layer {chosen}'s candidate runs anyway"
                )
            else:
                return Decision(
                    (0.0, 0.0),
                    np.zeros(h.n_bottom_actions),
                    None,
                    layers,
                    "state unknown at every layer tried: no torque",
                    self.at_target(bottom),
                )
        if self.require_progress:
            # Control only passes down: once a layer's candidate can, or the one above it
            # has delivered us to its goal, the layers above are not asked again.
            self._ceiling = min(self._ceiling, chosen if stop_at is None else max(stop_at - 1, 0))
        m = self.candidates[chosen]
        committed = self._committed_action(chosen, layers, bottom)
        if committed is not None:
            return committed
        if chosen == 0 and self.finishers and states[0] is not None:
            # At some of the target's nodes but not all: the module of one still missing
            # (the one with the highest max Q here) finishes the approach.
            group = [m, *self.finishers]
            missing = [k for k in group if int(h.layers[0].goals[k]) not in states[0].at]
            if missing and len(missing) < len(group):
                m = max(missing, key=lambda k: float(q0[k]))
                reason += (
                    f"; at {len(group) - len(missing)} of the target's {len(group)} module "
                    f"goals: module {int(h.layers[0].ids[m])} finishes"
                )
        s0 = states[0]
        if chosen == 0 and self.fitted and s0 is not None:
            # At one of the target's nodes, one no bottom module aims at still missing: its
            # fitted module finishes (the one with the highest max Q here), and keeps control
            # until at its node, while it knows the situation (max Q > 0).
            here = set(s0.at)
            if self._finishing is not None and (
                self._finishing in here or self.fitted[self._finishing].max_q(s0)[0] <= 0
            ):
                self._finishing = None
            missing = [g for g in self.fitted if g not in here]
            if self._finishing is None and missing and self.at_target(bottom):
                self._finishing = max(missing, key=lambda k: float(self.fitted[k].max_q(s0)[0]))
            if self._finishing is not None:
                a = self.fitted[self._finishing].greedy(s0)[0]
                reason += (
                    f"; node {self._finishing} of the target is missing: its fitted module finishes"
                )
                return Decision(
                    torques_from_weights(a), a, 0, layers, reason, self.at_target(bottom)
                )
        a, chain = h.act(chosen, m, bottom)
        if self.commit_steps > 0 and chosen >= 1 and len(chain) >= 2:
            self._commit = (chosen, chain[0][1], chain[1][1], self.commit_steps - 1)
        for lv, m in chain:
            layers[lv].active_index = m
            layers[lv].active_id = int(h.layers[lv].ids[m])
        torques = torques_from_weights(a) if len(a) == N_ACTIONS else (0.0, 0.0)
        return Decision(torques, a, chosen, layers, reason, self.at_target(bottom))

    def _committed_action(
        self, fresh: int, layers: list[LayerDecision], bottom: State | None
    ) -> Decision | None:
        """The committed upper choice's step (see ``commit_steps``), or None (released)."""
        if self._commit is None:
            return None
        lv, m_up, m_low, left = self._commit
        h = self.h
        states = h.states(bottom, lv)
        below = states[lv - 1]
        done = (
            left <= 0
            or below is None
            or int(h.layers[lv - 1].goals[m_low]) in below.at
            or (fresh == 0 and layers[0].can)
        )
        if done:
            self._commit = None
            return None
        self._commit = (lv, m_up, m_low, left - 1)
        a, chain = h.act(lv - 1, m_low, bottom)
        for ld in layers[lv:]:
            ld.active_index = ld.active_id = None
        layers[lv].active_index, layers[lv].active_id = m_up, int(h.layers[lv].ids[m_up])
        for k, m in chain:
            layers[k].active_index = m
            layers[k].active_id = int(h.layers[k].ids[m])
        torques = torques_from_weights(a) if len(a) == N_ACTIONS else (0.0, 0.0)
        reason = (
            f"layer {lv}'s choice committed: its layer {lv - 1} module "
            f"{int(h.layers[lv - 1].ids[m_low])} runs until at its goal ({left} steps left)"
        )
        return Decision(torques, a, lv, layers, reason, self.at_target(bottom))
