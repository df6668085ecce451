"""A Strata log with learner messages, for the plot tests (the learner itself is not on
main yet). Real messages of controller.messages, written by the real LogWriter, read
back by the plot tool like any run's log; the values follow a known script so a test
knows the answer."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from controller import messages
from controller.config import load_config
from controller.mcaplog.writer import LogWriter

TICKS = 300
#: (tick, kind, layer, module, state): bottom goals end as {0: 40, 2: 80, 3: 121, 4: 162 - 1}
EVENTS = [
    (0, "add", 0, 0, 40),  # wide, node (4, 4): centre of the image
    (10, "add", 0, 1, 81),  # omni, node (0, 0)
    (20, "add", 0, 2, 10),  # wide, node (1, 1)
    (30, "move", 0, 2, 80),  # -> wide, node (8, 8): bottom right
    (40, "add", 0, 3, 121),  # omni, node (4, 4)
    (50, "delete", 0, 1, 81),  # module 1 gone
    (60, "add", 0, 4, 161),  # omni, node (8, 8)
    (70, "add", 1, 0, 2),  # an upper layer's goal: not on the image planes
    (80, "layer", 1, -1, -1),  # a layer built: no goal change
]
FINAL_BOTTOM_GOALS = {0: 40, 2: 80, 3: 121, 4: 161}
#: modules per layer in the activations
LAYER_SIZES = (5, 3, 1)


def active_module(layer: int, tick: int) -> int:
    """The scripted active module: layer 0 switches every 60 ticks, none before tick 30."""
    if tick < 30:
        return -1
    return (tick // 60) % LAYER_SIZES[layer]


def write_learner_log(path: Path, seed: int = 11, world: str = "") -> dict[str, Any]:
    cfg = load_config(seed=seed)
    cfg.sim.world = world
    robot, period = cfg.robot.id, cfg.hal.period_s
    t0 = 1_800_000_000_000_000_000
    with LogWriter(path, config=cfg, seed=seed, queue_size=0) as w:
        ch = {}
        for topic in ("learner/activations", "learner/events", "sim/pose"):
            s = messages.schema_of(messages.TOPICS[topic])
            ch[topic] = w.add_channel(
                messages.key(robot, topic), s.name, s.encoding, s.data, s.message_encoding
            )
        ev = iter(EVENTS)
        nxt = next(ev, None)
        for tick in range(TICKS):
            stamp = t0 + round(tick * period * 1e9)
            while nxt is not None and nxt[0] == tick:
                _, kind, layer, module, state = nxt
                m = messages.LearnerEvent(
                    tick=tick,
                    stamp_ns=stamp,
                    kind=kind,
                    layer=layer,
                    module=module,
                    state=state,
                    detail_json="{}",
                )
                w.write(ch["learner/events"], m.SerializeToString(), stamp, stamp, tick)
                nxt = next(ev, None)
            acts = messages.Activations(tick=tick, stamp_ns=stamp, mode="task")
            for layer, n in enumerate(LAYER_SIZES):
                la = acts.layers.add(
                    layer=layer, active_module=active_module(layer, tick), target_module=0
                )
                la.goal_activation.extend(0.5 + 0.5 * math.sin(0.02 * tick + j) for j in range(n))
                la.q_active = la.goal_activation[la.active_module] if la.active_module >= 0 else 0.0
            w.write(ch["learner/activations"], acts.SerializeToString(), stamp, stamp, tick)
            pose = messages.SimPose(tick=tick, sim_time_ns=round(tick * period * 1e9))
            pose.robot.x, pose.robot.y, pose.robot.yaw = -3.0 + 0.01 * tick, 0.5, 0.0
            pose.ball.x, pose.ball.y = 1.0, 1.0
            w.write(ch["sim/pose"], pose.SerializeToString(), stamp, stamp, tick)
    return cfg
