"""The task agent: the strategy of paper 2.2.5 towards a target state."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from controller.learning.agents.base import AgentEvent, BaseAgent, Step, Views
from controller.learning.config import BottomConfig
from controller.learning.contrib import State
from controller.learning.hierarchy import Hierarchy
from controller.learning.strategy import TaskStrategy
from controller.learning.transitions import Transitions

log = logging.getLogger(__name__)


class TaskAgent(BaseAgent):
    """Runs :class:`~controller.learning.TaskStrategy` towards ``target`` (its bottom
    state) once the robot is at its start (:meth:`placed`), until ``reached(views)``,
    then holds it there.

    The task is judged on the target's own features by ``reached`` (the caller's
    judge, e.g. :func:`controller.task.reached` with tolerance ``tol``, the same test
    ``strata evaluate`` uses), not on the strategy's nearest node, which is only
    reported (``at_target_node``). Before the start: zero torques. From the first
    reach on (event ``reached``: the old one-tick figure), ``hold(views)`` drives
    (source ``task:hold``; e.g. :class:`controller.hold.HoldLaw`'s ``torques``), the
    strategy where it returns None (a re-approach); without ``hold``, zero torques.
    Reached and held: ``hold_ticks`` ticks within the tolerance without a break
    (event ``held``; 0: at the first reach).
    """

    def __init__(
        self,
        h: Hierarchy,
        bottom: BottomConfig,
        period_s: float,
        target: State,
        name: str,
        reached: Callable[[Views], bool],
        tol: float,
        hold: Callable[[Views], tuple[float, float] | None] | None = None,
        hold_ticks: int = 0,
        commit_steps: int = 0,
    ) -> None:
        super().__init__(h, bottom)
        self.period_s = period_s
        self.name = name
        self.reached = reached
        self.tol = tol
        self.hold, self.hold_ticks = hold, max(0, int(hold_ticks))
        self.strategy = TaskStrategy(h, target, commit_steps=commit_steps)
        self.start_tick: int | None = None  # the tick the start pose was placed at
        self.reached_tick: int | None = None  # the first tick within the tolerance
        self.held_tick: int | None = None  # the tick that completed the hold
        self.best_held_ticks = 0  # the longest unbroken span within the tolerance
        self.hold_breaks = 0  # times the robot left the tolerance after the first reach
        self._run_start: int | None = None
        self.at_node_tick: int | None = None  # first tick the strategy said at_target

    def placed(self, tick: int) -> None:
        """The robot is at its start from ``tick`` on (-1: placing failed, never start)."""
        self.start_tick = tick

    def start_detail(self) -> dict[str, Any]:
        """What the strategy aims at, for the ``task_start`` event."""
        s, h = self.strategy, self.h
        return {
            "candidates": s.candidates,
            "candidate_ids": [int(h.layers[lv].ids[m]) for lv, m in enumerate(s.candidates)],
            "target_g": s.target_g,
            "theta_q": s.theta_q,
        }

    def act(self, tick: int, views: Views) -> Step:
        bottom = self.bottom(views)
        if self.start_tick is None or tick < self.start_tick:
            return Step(0.0, 0.0, "task:placing", self.records(bottom))
        t_s = (tick - self.start_tick) * self.period_s
        events = self._judge(tick, t_s, self.reached(views))
        if self.reached_tick is not None:
            t = self.hold(views) if self.hold is not None else (0.0, 0.0)
            if t is not None:
                return Step(t[0], t[1], "task:hold", self.records(bottom), events)
        d = self.strategy.decide(bottom)
        if d.at_target and self.at_node_tick is None:
            # the strategy's own test: a nearest node in common with the target state
            self.at_node_tick = tick
            events.append(
                AgentEvent(
                    "at_target_node", tick, {"tick": tick, "time_s": t_s, "target": self.name}
                )
            )
        # every layer's activations here (the strategy fills only the layers it asked)
        recs = self.records(bottom)
        for ld, rec in zip(d.layers, recs, strict=False):
            rec.active_module = -1 if ld.active_id is None else int(ld.active_id)
            rec.q_active = float(ld.candidate_q) if ld.considered else math.nan
            rec.target_module = -1 if ld.candidate_id is None else int(ld.candidate_id)
        return Step(d.torques[0], d.torques[1], f"task:L{d.chosen_level}", recs, events)

    def _judge(self, tick: int, t_s: float, ok: bool) -> list[AgentEvent]:
        """This tick's verdict: the first reach, the hold's breaks and its completion."""
        events: list[AgentEvent] = []
        if not ok:
            if self._run_start is not None:
                self.hold_breaks += 1
            self._run_start = None
            return events
        if self.reached_tick is None:
            self.reached_tick = tick
            detail = {"tick": tick, "time_s": t_s, "target": self.name, "tol": self.tol}
            events.append(AgentEvent("reached", tick, detail))
            log.info("learner: target %s reached at tick %d (%.1f s)", self.name, tick, t_s)
        if self._run_start is None:
            self._run_start = tick
        span = tick - self._run_start
        self.best_held_ticks = max(self.best_held_ticks, span)
        if self.held_tick is None and span >= self.hold_ticks:
            self.held_tick = tick
            detail = {
                "tick": tick,
                "time_s": t_s,
                "target": self.name,
                "reached_s": (self.reached_tick - (self.start_tick or 0)) * self.period_s,
                "hold_s": round(self.hold_ticks * self.period_s, 6),
                "breaks": self.hold_breaks,
            }
            events.append(AgentEvent("held", tick, detail))
            log.info(
                "learner: target %s reached and held %.1f s at tick %d (%.1f s)",
                self.name,
                self.hold_ticks * self.period_s,
                tick,
                t_s,
            )
        return events

    def finish(self) -> tuple[dict[str, Any], Transitions | None]:
        return {
            "start_tick": self.start_tick,
            "reached_tick": self.reached_tick,
            "held_tick": self.held_tick,
            "best_held_s": self.best_held_ticks * self.period_s,
            "hold_breaks": self.hold_breaks,
            "at_target_node_tick": self.at_node_tick,
        }, None
