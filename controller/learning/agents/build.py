"""Building a layer from stored transitions, with what to report about it."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from controller.learning.agents.base import AgentEvent
from controller.learning.hierarchy import BuildReport, Hierarchy
from controller.learning.transitions import Transitions

log = logging.getLogger(__name__)


@dataclass
class LayerBuild:
    """A finished build: its report, its events (every add / move / delete, then a
    ``layer_built`` summary, all at tick 0) and its wall time (s)."""

    report: BuildReport
    events: list[AgentEvent]
    wall_s: float


def build_layer(
    h: Hierarchy, level: int, tr: Transitions, max_passes: int, heartbeat_s: float = 5.0
) -> LayerBuild:
    """Build layer ``level`` of ``h`` by self-distribution from ``tr``, logging a
    heartbeat every ``heartbeat_s`` (wall) while it runs: a build can take minutes."""
    log.info(
        "learner: building layer %d from %d transitions (%.0f s of robot time)",
        level,
        len(tr),
        float(tr.dt.sum()),
    )
    t0 = time.monotonic()
    done = threading.Event()

    def heartbeat() -> None:
        while not done.wait(heartbeat_s):
            log.info(
                "learner: still building layer %d, %.0f s so far", level, time.monotonic() - t0
            )

    threading.Thread(target=heartbeat, daemon=True).start()
    try:
        rep = h.build_layer(level, tr, max_passes=max_passes)
    finally:
        done.set()
    wall = time.monotonic() - t0
    events = [
        AgentEvent(ev.kind, 0, ev.to_dict(), ev.layer, ev.module_id, ev.goal) for ev in rep.events
    ]
    # count_steps are pass * N + n: turn them into robot time of exploration
    cum = np.concatenate([[0.0], np.cumsum(tr.dt)])
    N = len(tr)
    times = [float(p // N * cum[-1] + cum[min(p % N + 1, N)]) for p in rep.count_steps]
    L = h.layers[level]
    summary = {
        "level": level,
        "n_modules": rep.n_modules,
        "passes": rep.passes,
        "settled": rep.settled,
        "kinds": rep.kinds(),
        "counts": rep.counts,
        "count_steps": rep.count_steps,
        "count_times_s": times,
        "n_transitions": N,
        "data_s": float(cum[-1]),
        "goals": [int(x) for x in L.goals],
        "ids": [int(x) for x in L.ids],
        "build_wall_s": wall,
    }
    events.append(AgentEvent("layer_built", 0, summary, level))
    log.info(
        "learner: layer %d built in %.1f s: %d modules, %d passes, settled=%s, %s",
        level,
        wall,
        rep.n_modules,
        rep.passes,
        rep.settled,
        rep.kinds(),
    )
    return LayerBuild(rep, events, wall)
