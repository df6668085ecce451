"""The random explorer: random wheel torques held for random durations (the paper's
"moved at random", also the learning stage's first exploration). It answers every
vision message with a command for that tick, so the pipeline paces like the learner.
Seeded: the same seed gives the same torque sequence."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from controller import messages
from controller.bus import BusOptions, Node

log = logging.getLogger(__name__)


class RandomHold:
    """Uniform torques in [-1, 1]^2, each held for a uniform [min, max] seconds."""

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
        # A tick far before the hold's end (a vision message with a far-future tick,
        # replayed or hostile, or a restarted hal) must not pin this action for ever:
        # draw again, as at the end of a hold. Ticks that count up never do this.
        if tick >= self.until_tick or self.until_tick - tick > self._max_hold_ticks:
            left, right = self.rng.uniform(-1.0, 1.0, size=2)
            self.action = (float(left), float(right))
            ticks = max(1, round(self.rng.uniform(*self.hold) / self.period_s))
            self.until_tick = tick + ticks
        return self.action


def run(cfg: dict[str, Any], bus: BusOptions) -> int:
    ex = cfg["explorer"]
    policy = RandomHold(cfg["seed"], cfg["hal"]["period_s"], ex["hold_min_s"], ex["hold_max_s"])
    node = Node("explorer", cfg["robot"]["id"], bus)
    node.install_signal_handlers()
    with node:
        pub = node.publisher("wheels/command")

        def on_vision(msg: Any, seq: int, stamp_ns: int) -> None:
            left, right = policy.act(int(msg.tick))
            now = time.time_ns()
            pub.put(
                messages.WheelCommand(
                    tick=msg.tick, stamp_ns=now, left=left, right=right, source="explorer"
                ),
                seq=int(msg.tick),
                stamp_ns=now,
            )

        node.subscribe("vision/goal", on_vision)
        node.announce()
        node.stop.wait()
        node.report["commands"] = pub.count
        log.info("explorer: %d commands; drops %s", pub.count, node.drop_summary())
    return 0
