"""``strata run``'s bookkeeping beside :func:`controller.run.run_stack`: each robot
of a run as it is heard (:class:`RobotRun`), the stalled-hal warning, the tick rates
and the bus file ``strata doctor`` reads."""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path

from controller import bus as busmod
from controller.config import StrataConfig

log = logging.getLogger("controller.run")


class RobotRun:
    """One robot of a run: its id, its processes' names (``hal``, ``vision``, ... for
    one robot, ``hal-r1`` ... for several), its config file and its clock as heard."""

    def __init__(self, robot: str, index: int, own: list[str], multi: bool) -> None:
        self.id, self.index = robot, index
        self.keys = {n: (f"{n}-{robot}" if multi else n) for n in [*own, "hal"]}
        self.config = Path()
        self.tick, self.at = -1, 0.0
        self.arrivals: list[tuple[int, float]] = []
        self.stall = HalStall(label=self.keys["hal"])
        self.lost: str | None = None


class HalStall:
    """Says so when the hal stops ticking (frozen by SIGSTOP, hung, starved) for
    ``after_s`` seconds once it has begun, and when it ticks again: the run's only sign
    of a hal that is alive but not running (the peers' watchdogs see nothing: no
    tick, no command)."""

    def __init__(self, after_s: float = 2.0, label: str = "hal") -> None:
        self.after_s = after_s
        self.label = label
        self.reported = False
        self.reports = 0

    def check(self, tick: int, last_at: float, now: float) -> bool:
        """True while stalled; logs once per stall and once on recovery."""
        stalled = tick >= 0 and now - last_at > self.after_s
        if stalled and not self.reported:
            log.error(
                "%s has not ticked for %.1f s (last tick %d): frozen (SIGSTOP?) or hung",
                self.label,
                now - last_at,
                tick,
            )
            self.reported = True
            self.reports += 1
        elif not stalled and self.reported:
            log.warning("%s ticking again (tick %d)", self.label, tick)
            self.reported = False
        return stalled


def write_bus_file(bf: Path, cfg: StrataConfig, robot: str, bus: busmod.BusOptions) -> Path:
    """``bus-<robot>.json``: where ``strata doctor``, ``stop`` and ``view`` find the run."""
    try:
        bf.parent.mkdir(parents=True, exist_ok=True)
        bf.write_text(
            json.dumps(
                {
                    "robot": robot,
                    "endpoints": bus.connect + bus.listen,
                    "pid": os.getpid(),
                    "started": time.time(),
                    # what the recorder and the live view stamp with (strata view reads it)
                    "time_base": "robot" if cfg.hal.backend == "sim" else "wall",
                }
            )
        )
    except OSError:
        log.debug("could not write %s", bf, exc_info=True)
    return bf


def total_rate(rates: list[float]) -> float:
    """The robots' steady rates summed (those that ran long enough); NaN if none did."""
    ran = [r for r in rates if math.isfinite(r)]
    return sum(ran) if ran else float("nan")


def steady_rate(arrivals: list[tuple[int, float]], skip_s: float = 1.0) -> float:
    if len(arrivals) < 2:
        return float("nan")
    t_start = arrivals[0][1] + skip_s
    steady = [a for a in arrivals if a[1] >= t_start] or arrivals
    (k0, t0), (k1, t1) = steady[0], arrivals[-1]
    return (k1 - k0) / (t1 - t0) if t1 > t0 else float("nan")
