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

#: the representative torque levels of one wheel (the bottom layer's action grid)
LEVELS = np.array([-1.0, 0.0, 1.0])


class RandomHold:
    """Random torques, each pair held for a uniform [min, max] seconds.

    A pair is uniform in [-1, 1]^2, or with probability ``levels_share`` each wheel's
    torque is one of the representative levels {-1, 0, 1}. Why the levels: a pair
    drawn uniformly almost never drives straight (both wheels near +1 together), so
    from far off, facing the goal, where the omni image's node does not change while
    the robot closes in (3.3-9 m lie on one node), the bottom layer never sees that
    driving on leads to the goal; it learned to turn there and the robot dithered
    into the back wall (``strata demo --seed 23``; docs/evaluation.md). ``levels_share``
    0 (the default) draws exactly the stream it always did.
    """

    def __init__(
        self,
        seed: int,
        period_s: float,
        hold_min_s: float,
        hold_max_s: float,
        levels_share: float = 0.0,
    ) -> None:
        if not 0 < hold_min_s <= hold_max_s:
            raise ValueError(f"need 0 < hold_min_s <= hold_max_s, got {hold_min_s}, {hold_max_s}")
        if not 0.0 <= levels_share <= 1.0:
            raise ValueError(f"levels_share must be in [0, 1], got {levels_share}")
        self.rng = np.random.default_rng(seed)
        self.period_s = period_s
        self.hold = (hold_min_s, hold_max_s)
        self.levels_share = float(levels_share)
        self.until_tick = -1
        self.action = (0.0, 0.0)
        self._max_hold_ticks = max(1, round(hold_max_s / period_s))

    def act(self, tick: int) -> tuple[float, float]:
        # A tick far before the hold's end (a vision message with a far-future tick,
        # replayed or hostile, or a restarted hal) must not pin this action for ever:
        # draw again, as at the end of a hold. Ticks that count up never do this.
        if tick >= self.until_tick or self.until_tick - tick > self._max_hold_ticks:
            # share 0 draws nothing extra, so the default stream is the one it always was
            if self.levels_share > 0 and self.rng.uniform() < self.levels_share:
                left, right = self.rng.choice(LEVELS, size=2)
            else:
                left, right = self.rng.uniform(-1.0, 1.0, size=2)
            self.action = (float(left), float(right))
            ticks = max(1, round(self.rng.uniform(*self.hold) / self.period_s))
            self.until_tick = tick + ticks
        return self.action

    @classmethod
    def from_config(cls, seed: int, period_s: float, ex: dict[str, Any]) -> RandomHold:
        """From the ``[explorer]`` table (``levels_share`` optional, default 0)."""
        return cls(
            seed,
            period_s,
            ex["hold_min_s"],
            ex["hold_max_s"],
            float(ex.get("levels_share", 0.0)),
        )


def run(cfg: dict[str, Any], bus: BusOptions) -> int:
    ex = cfg["explorer"]
    policy = RandomHold.from_config(cfg["seed"], cfg["hal"]["period_s"], ex)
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
