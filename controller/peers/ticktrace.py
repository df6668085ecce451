"""Per-tick stage timestamps of the lockstep pipeline, for ``bench/pipeline.py --trace``.

Off unless ``STRATA_TICK_TRACE`` names a directory: then each peer process marks
(tick, stage, ``time.monotonic_ns()``) at the points of its tick (the hal: render,
put, command arrival, wake, physics; vision: arrival, decode, segment, put; the
explorer: arrival, put) and writes them to ``<dir>/<node>.csv`` when it closes.
CLOCK_MONOTONIC is one clock for every process of the machine, so the files of one
run line up into one timeline per tick (:func:`load_traces`). Off, a mark is one
attribute test.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

#: the environment variable naming the trace directory
ENV = "STRATA_TICK_TRACE"


class TickTrace:
    """The stage marks of one peer process (a no-op unless ``STRATA_TICK_TRACE`` is set)."""

    def __init__(self, node: str, directory: str | None = None) -> None:
        d = os.environ.get(ENV, "") if directory is None else directory
        self.path = Path(d) / f"{node}.csv" if d else None
        self.on = self.path is not None
        self._rows: list[tuple[int, str, int]] = []

    def mark(self, tick: int, stage: str, t_ns: int | None = None) -> None:
        """Stage ``stage`` of tick ``tick`` happened now (or at ``t_ns``, monotonic)."""
        if self.on:
            self._rows.append((tick, stage, time.monotonic_ns() if t_ns is None else t_ns))

    def close(self) -> None:
        """Write the marks (once); nothing when off."""
        if self.path is None or not self._rows:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("w") as f:
            f.write("tick,stage,t_ns\n")
            f.writelines(f"{k},{s},{t}\n" for k, s, t in self._rows)
        self._rows = []


def load_traces(directory: Path) -> dict[int, dict[str, int]]:
    """tick -> {"<node>.<stage>": t_ns} of every trace file in ``directory`` (the first
    mark of a stage in a tick is kept)."""
    out: dict[int, dict[str, int]] = {}
    for path in sorted(Path(directory).glob("*.csv")):
        node = path.stem
        with path.open() as f:
            next(f, None)
            for line in f:
                k, stage, t = line.rstrip("\n").split(",")
                out.setdefault(int(k), {}).setdefault(f"{node}.{stage}", int(t))
    return out


#: a lockstep tick's critical path with the random explorer: (label, from mark, to
#: mark); the last one ends at the next tick's ``hal.begin``
CRITICAL_PATH: list[tuple[str, str, str]] = [
    ("hal: render wide", "hal.begin", "hal.wide.rendered"),
    ("hal: encode + put wide", "hal.wide.rendered", "hal.wide.put"),
    ("hal: render omni", "hal.wide.put", "hal.omni.rendered"),
    ("hal: encode + put omni", "hal.omni.rendered", "hal.omni.put"),
    ("hop hal -> vision (omni image)", "hal.omni.put", "vision.camera/omni/image.arrive"),
    ("vision: check + decode omni", "vision.camera/omni/image.arrive", "vision.omni.decoded"),
    ("vision: pair + segment", "vision.omni.decoded", "vision.segmented"),
    ("vision: encode + put goal", "vision.segmented", "vision.put"),
    ("hop vision -> explorer", "vision.put", "explorer.vision/goal.arrive"),
    ("explorer: decode, act, put command", "explorer.vision/goal.arrive", "explorer.put"),
    ("hop explorer -> hal", "explorer.put", "hal.wheels/command.arrive"),
    ("hal: check + decode command", "hal.wheels/command.arrive", "hal.offer"),
    ("hal: lockstep wake", "hal.offer", "hal.woke"),
    ("hal: apply command", "hal.woke", "hal.applied"),
    ("hal: physics", "hal.applied", "hal.stepped"),
    ("hal: to the next tick", "hal.stepped", "hal.begin+1"),
]

#: work beside the critical path: (label, from, to)
BESIDE: list[tuple[str, str, str]] = [
    ("hal: state, pose, clock puts (while vision works)", "hal.omni.put", "hal.published"),
    ("hal: idle, waiting for the command", "hal.published", "hal.woke"),
    (
        "vision: wide image, arrival -> decoded",
        "vision.camera/wide/image.arrive",
        "vision.wide.decoded",
    ),
]

#: a speculating hal's tick (controller.peers.speculation): the tick's frames (rendered
#: on the guess) and state handed to the put thread, then the guess of the next tick
#: (checkpoint, step, render) and the wait for the command; the puts run beside
SPECULATING: list[tuple[str, str, str]] = [
    ("hal: read state + pose, queue the puts", "hal.begin", "hal.queued"),
    ("hal: checkpoint (every 8th tick)", "hal.queued", "hal.spec.saved"),
    ("hal: apply guess + physics", "hal.spec.saved", "hal.spec.stepped"),
    ("hal: render both cameras", "hal.spec.stepped", "hal.spec.rendered"),
    ("hal: wait for the command after the guess", "hal.spec.rendered", "hal.woke"),
    ("hal: to the next tick", "hal.woke", "hal.begin+1"),
    ("the tick", "hal.begin", "hal.begin+1"),
    ("beside: the put thread's puts, tick start -> done", "hal.begin", "hal.published"),
    ("beside: puts done -> command at the hal", "hal.published", "hal.wheels/command.arrive"),
]


def _span(tr: dict[int, dict[str, int]], k: int, a: str, b: str) -> float | None:
    t = tr.get(k, {})
    if b.endswith("+1"):
        u, b = tr.get(k + 1, {}), b[:-2]
    else:
        u = t
    if a in t and b in u:
        return (u[b] - t[a]) / 1e3
    return None


def breakdown(
    tr: dict[int, dict[str, int]], spans: list[tuple[str, str, str]], skip: int = 100
) -> list[tuple[str, float, float, int]]:
    """(label, median us, mean us, ticks) of each span over the ticks after the first
    ``skip`` (start-up) and before the last one."""
    import statistics

    ks = sorted(tr)[skip:-1]
    out = []
    for label, a, b in spans:
        xs = [x for k in ks if (x := _span(tr, k, a, b)) is not None]
        med = statistics.median(xs) if xs else float("nan")
        mean = statistics.fmean(xs) if xs else float("nan")
        out.append((label, med, mean, len(xs)))
    return out
