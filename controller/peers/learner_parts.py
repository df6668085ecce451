"""The learner peer's parts below its wiring: choosing the mode's agent, the messages
it publishes, asking the hal for the start pose, and the no-vision watchdog.

The learning itself is in :mod:`controller.learning.agents` (numpy only); this module
joins it to the bus's messages, the task's target files and the wall clock.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from controller import messages
from controller.bus import Node
from controller.config import StrataConfig
from controller.learning import Hierarchy, LearningConfig, load, save
from controller.learning.agents import (
    Agent,
    AgentEvent,
    BottomRefiner,
    Idle,
    LayerExplorer,
    LayerRecord,
    RandomExplorer,
    RandomHold,
    TaskAgent,
    build_layer,
)
from controller.learning.agents.base import Step, Views
from controller.learning.transition_store import load_transitions
from controller.learning.transitions import Transitions
from controller.peers.fleet_parts import publisher_for
from controller.targets import default_targets_path
from controller.task import DEFAULT_TOL, Features, Target, load_targets, reached
from hal.errors import ConfigError

if TYPE_CHECKING:
    from controller.peers.learner_peer import LearnerOptions

log = logging.getLogger(__name__)

MODES = ("explore", "refine", "task", "build")


def parse_pose(text: str) -> tuple[float, float, float]:
    """``x,y,yaw`` (m, m, rad) -> a finite pose."""
    try:
        x, y, yaw = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--start must be x,y,yaw (m, m, rad), got {text!r}") from None
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise ConfigError(f"--start must be finite, got {text!r}")
    return x, y, yaw


def load_hierarchy(path: str | None, lcfg: LearningConfig) -> Hierarchy:
    """The hierarchy in ``path`` if that file exists, else an empty one."""
    if path and Path(path).is_file():
        h = load(path)
        sizes = [L.n_modules for L in h.layers]
        log.info("learner: loaded hierarchy %s: %s modules per layer", path, sizes)
        return h
    return Hierarchy(lcfg)


def loaded_events(h: Hierarchy, path: str | None) -> list[AgentEvent]:
    """One ``hierarchy_loaded`` event per layer of a hierarchy read from ``path``
    (none for a new one): the file, the layer's module ids and each module's goal, so
    a log of a run that loads its hierarchy (the task) says what it ran with and
    ``strata log plot`` can draw its goals."""
    return [
        AgentEvent(
            "hierarchy_loaded",
            0,
            {
                "path": str(path),
                "level": L.level,
                "n_modules": L.n_modules,
                "ids": [int(x) for x in L.ids],
                "goals": [int(x) for x in L.goals],
            },
            L.level,
        )
        for L in h.layers
    ]


def load_target(opts: LearnerOptions, robot: str) -> Target:
    """``opts.target`` from ``opts.targets``, or from the robot's default targets file
    (:func:`controller.targets.default_targets_path`, where ``strata target record``
    saves)."""
    path = opts.targets or str(default_targets_path(robot))
    if not Path(path).is_file():
        raise ConfigError(
            f"task mode: no targets file {path} (record one: strata target record NAME, "
            "or pass --targets FILE)"
        )
    targets = {t.name: t for t in load_targets(path)}
    if opts.target not in targets:
        raise ConfigError(f"target {opts.target!r} not in {path}; known: {', '.join(targets)}")
    return targets[opts.target]


def make_agent(
    cfg: StrataConfig, lcfg: LearningConfig, h: Hierarchy, opts: LearnerOptions
) -> tuple[Agent, AgentEvent | None]:
    """The agent of ``opts.mode`` (and ``opts.level``) over ``h``, and for a task its
    ``task_start`` event (the target, what the strategy aims at, the start)."""
    if opts.mode not in MODES:
        raise ConfigError(f"learner mode must be one of {', '.join(MODES)}, got {opts.mode!r}")
    period_s = float(cfg.hal.period_s)
    if opts.mode == "explore" and opts.level == 0:
        ex = cfg.explorer
        hold = RandomHold(lcfg.seed, period_s, ex.hold_min_s, ex.hold_max_s, ex.torques)
        return RandomExplorer(h, lcfg.bottom, hold, period_s), None
    if opts.mode == "refine":  # layer 0's modules at random: more bottom experience
        ex = cfg.explorer
        agent = BottomRefiner(
            h,
            lcfg.bottom,
            period_s,
            opts.explore_seed,
            ex.refine_bonus,
            ex.refine_hold_max_s,
            ex.hold_min_s,
        )
        return agent, None
    if opts.mode == "explore":
        ex = LayerExplorer(h, lcfg.bottom, int(opts.level), period_s, opts.explore_seed)
        return ex, None
    if opts.mode != "task":
        return Idle(h, lcfg.bottom, opts.mode), None
    t = load_target(opts, str(cfg.robot.id))
    st = lcfg.bottom.state(t.features.views())
    if st is None:
        raise ConfigError(f"target {t.name!r}: no camera sees the goal there")

    def judge(views: dict[str, Any]) -> bool:
        # judged on the target state itself, as strata evaluate does
        return reached(Features(views["wide"], views["omni"]), t.features, DEFAULT_TOL)

    from controller.hold import HoldLaw

    law = HoldLaw(t.features, period_s, cfg.task.hold, DEFAULT_TOL)

    def hold(views: dict[str, Any]) -> tuple[float, float] | None:
        return law.torques(Features(views["wide"], views["omni"]))

    agent = TaskAgent(
        h,
        lcfg.bottom,
        period_s,
        st,
        t.name,
        judge,
        DEFAULT_TOL,
        hold=hold,
        hold_ticks=round(cfg.task.hold_s / period_s),
        commit_steps=cfg.task.commit_steps(period_s),
    )
    detail = {"target": t.to_dict(), **agent.start_detail(), "start": opts.start}
    return agent, AgentEvent("task_start", -1, detail, layer=h.top)


class Outbox:
    """The learner's publishers of one robot (default the node's): commands,
    activations and events. ``last_tick()``: the tick an event of no step of its own is
    stamped with."""

    def __init__(self, node: Node, last_tick: Callable[[], int], robot: str | None = None) -> None:
        robot = robot or node.robot  # a learner serving several robots: one Outbox each
        self.cmd = publisher_for(node, robot, "wheels/command")
        self.act = publisher_for(node, robot, "learner/activations")
        self.ev = publisher_for(node, robot, "learner/events")
        self.last_tick = last_tick

    def command(self, tick: int, left: float, right: float, source: str) -> None:
        now = time.time_ns()
        msg = messages.WheelCommand(tick=tick, stamp_ns=now, left=left, right=right, source=source)
        self.cmd.put(msg, seq=tick, stamp_ns=now)

    def activations(self, tick: int, source: str, layers: list[LayerRecord]) -> None:
        recs = [messages.LayerActivation(**vars(r)) for r in layers]
        msg = messages.Activations(tick=tick, stamp_ns=time.time_ns(), mode=source, layers=recs)
        self.act.put(msg, seq=tick)

    def event(self, ev: AgentEvent) -> None:
        now = time.time_ns()
        msg = messages.LearnerEvent(
            tick=max(0, ev.tick),
            stamp_ns=now,
            kind=ev.kind,
            layer=ev.layer,
            module=ev.module,
            state=ev.state,
            detail_json=json.dumps(ev.detail or {}, default=float),
        )
        self.ev.put(msg, stamp_ns=now)

    def note(self, kind: str, detail: dict[str, Any], tick: int | None = None) -> None:
        """An event of the peer's own (placing, the phase's end)."""
        self.event(AgentEvent(kind, self.last_tick() if tick is None else tick, detail))


def build_first(h: Hierarchy, opts: LearnerOptions, out: Outbox) -> None:
    """``opts.build_level`` from ``opts.build_data``: build, publish its events, save."""
    if opts.build_level is None:
        return
    if not opts.build_data:
        raise ConfigError("--build-level needs --build-data FILE")
    tr = load_transitions(opts.build_data)
    for ev in build_layer(h, opts.build_level, tr, opts.max_passes).events:
        out.event(ev)
    save_hierarchy(h, opts.hierarchy)


def save_hierarchy(h: Hierarchy, path: str | None) -> None:
    if h.layers and path:
        save(h, path)


def place_start(node: Node, out: Outbox, agent: TaskAgent, text: str, lock: threading.Lock) -> None:
    """Ask the hal (``sim/place``) to place the robot at ``text`` (x,y,yaw), retried
    for up to 30 s until it answers; the task starts at the tick it was placed at
    (from where the robot is, if no answer came; never, if the hal refused)."""
    pose = parse_pose(text)
    payload = json.dumps({"x": pose[0], "y": pose[1], "yaw": pose[2]})
    deadline = time.monotonic() + 30.0
    while not node.stop.is_set() and time.monotonic() < deadline:
        for reply in node.get("sim/place", payload, timeout_s=5.0):
            ok = getattr(reply, "ok", None)
            if ok is None:
                continue
            ans = json.loads(ok.payload.to_bytes())
            if "error" in ans:
                log.error("learner: sim/place refused %s: %s", pose, ans["error"])
                out.note("place_failed", ans)
                agent.placed(-1)
                return
            with lock:
                agent.placed(int(ans["tick"]))
            out.note("placed", {"pose": pose, "tick": int(ans["tick"])}, int(ans["tick"]))
            log.info("learner: robot placed at %s at tick %d", pose, ans["tick"])
            return
        time.sleep(0.1)
    log.error("learner: no answer to sim/place; the task runs from where the robot is")
    with lock:
        agent.placed(0)


class VisionWatchdog:
    """No vision for ``timeout_s`` (wall): no state, so no motion. :meth:`seen` on
    every vision tick; :meth:`run` (a thread) calls ``on_blind(next_tick)`` every
    ~0.1 s while vision stays away, holding ``lock`` as it checks."""

    def __init__(self, timeout_s: float, lock: threading.Lock, stop: threading.Event) -> None:
        self.timeout_s = float(timeout_s)
        self.lock = lock
        self.stop = stop
        self.last_vision = time.monotonic()
        self.last_tick = -1
        self.blind = False

    def seen(self, tick: int) -> None:
        """Vision's message of ``tick`` has come (call with ``lock`` held)."""
        self.last_vision = time.monotonic()
        self.last_tick = tick
        if self.blind:
            log.warning("learner: vision is back at tick %d", tick)
            self.blind = False

    def run(self, on_blind: Callable[[int], None]) -> None:
        timeout = self.timeout_s
        while not self.stop.wait(min(0.1, timeout / 2)):
            with self.lock:
                stale = time.monotonic() - self.last_vision
                if stale < timeout or self.last_tick < 0:
                    continue
                if not self.blind:
                    log.warning(
                        "learner: no vision for %.1f s (last tick %d): commanding zero torques",
                        stale,
                        self.last_tick,
                    )
                    self.blind = True
                tick = self.last_tick + 1
            on_blind(tick)


class GoalLostStop:
    """The task's stop for a goal lost too long: no camera sees the goal for more than
    ``timeout_s`` of robot time (ticks times ``period_s``) while the task drives, and
    the task stops for good (zero torques, source "task:goal-lost", a ``goal_lost``
    event): a robot that has lost what it steers by is not left to wander. 0: never."""

    def __init__(self, agent: TaskAgent, timeout_s: float, period_s: float) -> None:
        self.agent = agent
        self.timeout_s = float(timeout_s)
        self.period_s = float(period_s)
        self.unseen_since: int | None = None
        self.stopped_tick: int | None = None

    def act(self, tick: int, views: Views) -> Step:
        if self.stopped_tick is not None:
            return Step(0.0, 0.0, "task:goal-lost", self.agent.records(self.agent.bottom(views)))
        step = self.agent.act(tick, views)
        if not step.source.startswith("task:L") or any(v is not None for v in views.values()):
            self.unseen_since = None
            return step
        if self.unseen_since is None:
            self.unseen_since = tick
        lost_s = (tick - self.unseen_since) * self.period_s
        if self.timeout_s <= 0 or lost_s <= self.timeout_s:
            return step
        self.stopped_tick = tick
        detail = {"tick": tick, "lost_s": lost_s, "timeout_s": self.timeout_s}
        log.error(
            "learner: no camera has seen the goal for %.1f s (> %.1f s): task stopped, zero "
            "torques (restart the task to go on)",
            lost_s,
            self.timeout_s,
        )
        event = AgentEvent("goal_lost", tick, detail)
        return Step(0.0, 0.0, "task:goal-lost", step.layers, [*step.events, event])

    def finish(self) -> tuple[dict[str, Any], Transitions | None]:
        figures, tr = self.agent.finish()
        return {**figures, "goal_lost_tick": self.stopped_tick}, tr
