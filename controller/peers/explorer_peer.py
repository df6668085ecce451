"""The random explorer: random wheel torques held for random durations (the paper's
"moved at random", :class:`~controller.learning.agents.RandomHold`). It answers the first
vision message of each tick with a command for that tick (later ones are counted), so the pipeline paces like the learner.
Seeded: the same seed gives the same torque sequence."""

from __future__ import annotations

import logging
import time
from typing import Any

from controller import messages
from controller.bus import BusOptions, Node
from controller.config import StrataConfig
from controller.learning.agents import RandomHold
from controller.peers.lockstep import OncePerTick
from controller.peers.ticktrace import TickTrace

__all__ = ["run"]

log = logging.getLogger(__name__)


def run(cfg: StrataConfig, bus: BusOptions) -> int:
    ex = cfg.explorer
    policy = RandomHold(cfg.seed, cfg.hal.period_s, ex.hold_min_s, ex.hold_max_s, ex.torques)
    node = Node("explorer", cfg.robot.id, bus)
    node.install_signal_handlers()
    with node:
        pub = node.publisher("wheels/command")
        once = OncePerTick()
        trace = TickTrace("explorer")

        def on_vision(msg: Any, seq: int, stamp_ns: int) -> None:
            if (why := once.admit(int(msg.tick))) is not None:
                node.drop("vision/goal", why, f"tick {msg.tick}")
                return
            left, right = policy.act(int(msg.tick))
            now = time.time_ns()
            pub.put(
                messages.WheelCommand(
                    tick=msg.tick, stamp_ns=now, left=left, right=right, source="explorer"
                ),
                seq=int(msg.tick),
                stamp_ns=now,
            )
            trace.mark(int(msg.tick), "put")

        node.subscribe("vision/goal", on_vision, trace=trace)
        node.announce()
        node.stop.wait()
        node.report["commands"] = pub.count
        trace.close()
        log.info("explorer: %d commands; drops %s", pub.count, node.drop_summary())
    return 0
