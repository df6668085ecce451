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

import dataclasses
import json
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.bus import BusOptions, Node
from controller.config import StrataConfig, learning_config
from controller.fleet import robot_seed
from controller.learning import LearningError
from controller.learning.agents import TaskAgent
from controller.learning.transition_store import save_transitions
from controller.learning.transitions import Transitions
from controller.peers import learner_parts as parts
from controller.peers.fleet_parts import announce_for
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


class Lane:
    """One robot the learner drives: its agent (its own segmentation and exploration
    state: no transition spans two robots), watchdog and publishers."""

    def __init__(self, node: Node, robot: str, index: int, lock: threading.Lock, opts: Any) -> None:
        self.robot, self.index = robot, index
        self.dog = parts.VisionWatchdog(opts.vision_timeout, lock, node.stop)
        self.out = parts.Outbox(node, lambda: self.dog.last_tick, robot)
        self.agent: Any = None
        self.task: TaskAgent | None = None


def run(
    cfg: StrataConfig, bus: BusOptions, opts: LearnerOptions, robots: list[str] | None = None
) -> int:
    """The learner until SIGINT / SIGTERM. ``robots`` (default the config's one): every
    robot it drives, each with its own agent over the one hierarchy; the transitions
    they gathered are pooled robot by robot in this order (each in its tick order)."""
    fleet = list(robots or [str(cfg.robot.id)])
    node = Node("learner", fleet[0], bus)
    node.install_signal_handlers()
    lcfg, lock = learning_config(cfg), threading.Lock()
    with node:
        lanes = [Lane(node, r, i, lock, opts) for i, r in enumerate(fleet)]
        out = lanes[0].out  # the hierarchy's own events go to the first robot's keys
        try:
            if opts.mode == "task" and len(lanes) > 1:
                raise ConfigError("the task runs one robot; give the learner one (--robots)")
            h = parts.load_hierarchy(opts.hierarchy, lcfg)
            if opts.wait_recorder:  # the build's and the task's first events must be logged
                node.wait_for_peers(["recorder"], 10.0)
                time.sleep(0.3)
            for ev in parts.loaded_events(h, opts.hierarchy):
                out.event(ev)
            parts.build_first(h, opts, out)
            start_event = None
            for ln in lanes:
                lopts, llcfg = lane_options(opts, lcfg, h, ln.index)
                ln.agent, ev0 = parts.make_agent(cfg, llcfg, h, lopts)
                start_event = start_event or ev0
                ln.task = ln.agent if isinstance(ln.agent, TaskAgent) else None
                if ln.task is not None:
                    ln.agent = parts.GoalLostStop(
                        ln.task, opts.goal_lost_s, float(cfg.hal.period_s)
                    )
        except (LearningError, ConfigError) as exc:
            log.error("learner: %s", exc)
            return 2
        if start_event is not None:
            out.event(start_event)
        task = lanes[0].task
        start_here = task is not None and not opts.start  # placed by hand: from the first tick

        def on_vision_of(ln: Lane) -> Any:
            def on_vision(msg: Any, seq: int, stamp_ns: int) -> None:
                nonlocal start_here
                tick = int(msg.tick)
                with lock:
                    ln.dog.seen(tick)
                    if start_here and ln.task is not None:
                        ln.task.placed(tick)
                        start_here = False
                    step = ln.agent.act(tick, Features.from_message(msg).views())
                    for ev in step.events:
                        ln.out.event(ev)
                ln.out.command(tick, step.left, step.right, step.source)
                ln.out.activations(tick, step.source, step.layers)

            return on_vision

        def blind_of(ln: Lane) -> Any:
            def blind(tick: int) -> None:
                ln.out.command(tick, 0.0, 0.0, "learner:no-vision")

            return blind

        for ln in lanes:
            node.subscribe("vision/goal", on_vision_of(ln), robot=ln.robot)
        with announce_for(node, fleet):
            for ln in lanes:
                threading.Thread(target=ln.dog.run, args=(blind_of(ln),), daemon=True).start()
            if task is not None and opts.start:
                args = (node, out, task, opts.start, lock)
                threading.Thread(target=parts.place_start, args=args, daemon=True).start()
            node.stop.wait()
            with lock:
                finished = [(ln.robot, *ln.agent.finish()) for ln in lanes]
                # a build phase's layer is its build_level (its --level is the unused default)
                level = opts.build_level if opts.mode == "build" else opts.level
                summary = {"mode": opts.mode, "level": level}
                if len(lanes) == 1:
                    summary["last_tick"] = lanes[0].dog.last_tick
                    summary.update(finished[0][1])
                    tr, robot_of = finished[0][2], None
                else:
                    summary["last_tick"] = {ln.robot: ln.dog.last_tick for ln in lanes}
                    tr, robot_of = pool([(r, t) for r, _, t in finished])
                    summary.update(pooled_figures([(r, f) for r, f, _ in finished]))
                if tr is not None and opts.data_out:
                    extra = None if robot_of is None else {"robot": robot_of}
                    save_transitions(tr, opts.data_out, extra=extra)
                parts.save_hierarchy(h, opts.hierarchy)
            out.note("phase_end", summary)
            time.sleep(0.2)
        log.info("learner: %s; drops %s", json.dumps(summary, default=str), node.drop_summary())
    return 0


def lane_options(opts: LearnerOptions, lcfg: Any, h: Any, index: int) -> tuple[LearnerOptions, Any]:
    """Robot ``index``'s options and learning config: its random torques and the
    modules it explores drawn with its own seeds (:func:`controller.fleet.robot_seed`;
    robot 0's are the learner's own, so one robot is the run it always was)."""
    if index == 0:
        return opts, lcfg
    lopts = dataclasses.replace(opts)
    if opts.mode == "explore" and opts.level >= 1:
        # the hierarchy's own draw when none was given (Hierarchy.explorer)
        base = (
            opts.explore_seed if opts.explore_seed is not None else h.cfg.seed + 1000 * opts.level
        )
        lopts.explore_seed = robot_seed(base, index)
    return lopts, dataclasses.replace(lcfg, seed=robot_seed(lcfg.seed, index))


def pool(parts_: list[tuple[str, Transitions | None]]) -> tuple[Transitions, np.ndarray]:
    """The robots' transitions one after the other, in the order given (robot by robot,
    each in its own tick order: the same pool whatever order the messages arrived in),
    and each transition's robot index."""
    tr, robot_of = Transitions.empty(), []
    for i, (_, t) in enumerate(parts_):
        if t is not None and len(t):
            tr = tr.concat(t)
            robot_of.append(np.full(len(t), i, dtype=np.int64))
    return tr, (np.concatenate(robot_of) if robot_of else np.zeros(0, dtype=np.int64))


def pooled_figures(figures: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """The robots' figures summed where they are counts (frames, transitions, visible,
    outcomes), and each robot's own under ``robots``."""
    out: dict[str, Any] = {"robots": {r: f for r, f in figures}}
    for key in ("frames", "transitions", "visible"):
        if any(key in f for _, f in figures):
            out[key] = sum(int(f.get(key) or 0) for _, f in figures)
    if any("outcomes" in f for _, f in figures):
        total: dict[str, int] = {}
        for _, f in figures:
            for k, v in (f.get("outcomes") or {}).items():
                total[k] = total.get(k, 0) + int(v)
        out["outcomes"] = total
    return out
