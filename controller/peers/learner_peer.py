"""The learner peer (``strata node learner``): the layered learner on the bus.

It answers every ``vision/goal`` tick with that tick's ``wheels/command`` (lockstep),
decided by the mode's agent (:mod:`controller.learning.agents`), and publishes each
built layer's activations (``learner/activations``) and every change of the hierarchy
(``learner/events``) for the MCAP log. A ``build_level`` is built before the first
tick (the hal waits for this peer's liveliness token, declared after it), so the
heavy fitting never runs inside a lockstep phase. No vision for ``vision_timeout`` s
(wall): zero torques, source "learner:no-vision" (an unknown state, no camera seeing
the goal, is not that: the agent handles it).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

from controller.bus import BusOptions, Node
from controller.config import StrataConfig, learning_config
from controller.learning import LearningError
from controller.learning.agents import TaskAgent
from controller.learning.transition_store import save_transitions
from controller.peers import learner_parts as parts
from controller.task import Features
from hal.errors import ConfigError

__all__ = ["LearnerOptions", "run"]

log = logging.getLogger(__name__)


@dataclass
class LearnerOptions:
    """What the learner does (the ``strata node learner`` flags of the same names)."""

    mode: str = "explore"  # explore, refine, task or build (learner_parts.MODES)
    level: int = 0  # explore: the layer to gather experience for (0: random torques)
    hierarchy: str | None = None  # the hierarchy file (.npz) to load and save
    data_out: str | None = None  # explore: write the gathered transitions here (.npz)
    build_level: int | None = None  # build this layer before the first tick ...
    build_data: str | None = None  # ... from these transitions (.npz)
    max_passes: int = 5  # self-distribution passes
    targets: str | None = None  # task: targets JSON (controller.task.save_targets)
    target: str = "front"  # task: the target's name
    start: str | None = None  # task: start pose x,y,yaw (m, m, rad), placed via sim/place
    wait_recorder: bool = False  # wait (up to 10 s) for the recorder before publishing
    vision_timeout: float = 1.0  # no vision for this long (s, wall): zero torques
    explore_seed: int | None = None  # explore --level >= 1, refine: draw modules with this seed
    goal_lost_s: float = 5.0  # task: no camera sees the goal this long (s, robot): stop (0: never)


def run(cfg: StrataConfig, bus: BusOptions, opts: LearnerOptions) -> int:
    node = Node("learner", cfg.robot.id, bus)
    node.install_signal_handlers()
    lcfg, lock = learning_config(cfg), threading.Lock()
    with node:
        dog = parts.VisionWatchdog(opts.vision_timeout, lock, node.stop)
        out = parts.Outbox(node, lambda: dog.last_tick)
        try:
            h = parts.load_hierarchy(opts.hierarchy, lcfg)
            if opts.wait_recorder:  # the build's and the task's first events must be logged
                node.wait_for_peers(["recorder"], 10.0)
                time.sleep(0.3)
            for ev in parts.loaded_events(h, opts.hierarchy):
                out.event(ev)
            parts.build_first(h, opts, out)
            agent, start_event = parts.make_agent(cfg, lcfg, h, opts)
            task = agent if isinstance(agent, TaskAgent) else None
            if task is not None:
                agent = parts.GoalLostStop(task, opts.goal_lost_s, float(cfg.hal.period_s))
        except (LearningError, ConfigError) as exc:
            log.error("learner: %s", exc)
            return 2
        if start_event is not None:
            out.event(start_event)

        start_here = task is not None and not opts.start  # placed by hand: from the first tick

        def on_vision(msg: Any, seq: int, stamp_ns: int) -> None:
            nonlocal start_here
            tick = int(msg.tick)
            with lock:
                dog.seen(tick)
                if start_here and task is not None:
                    task.placed(tick)
                    start_here = False
                step = agent.act(tick, Features.from_message(msg).views())
                for ev in step.events:
                    out.event(ev)
            out.command(tick, step.left, step.right, step.source)
            out.activations(tick, step.source, step.layers)

        def blind(tick: int) -> None:
            out.command(tick, 0.0, 0.0, "learner:no-vision")

        node.subscribe("vision/goal", on_vision)
        node.announce()
        threading.Thread(target=dog.run, args=(blind,), daemon=True).start()
        if task is not None and opts.start:
            args = (node, out, task, opts.start, lock)
            threading.Thread(target=parts.place_start, args=args, daemon=True).start()
        node.stop.wait()
        with lock:
            figures, tr = agent.finish()
            # a build phase's layer is its build_level (its --level is the unused default)
            level = opts.build_level if opts.mode == "build" else opts.level
            summary = {"mode": opts.mode, "level": level, "last_tick": dog.last_tick}
            summary.update(figures)
            if tr is not None and opts.data_out:
                save_transitions(tr, opts.data_out)
            parts.save_hierarchy(h, opts.hierarchy)
        out.note("phase_end", summary)
        time.sleep(0.2)
        log.info("learner: %s; drops %s", json.dumps(summary, default=str), node.drop_summary())
    return 0
