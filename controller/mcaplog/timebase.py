"""Robot time for the logs of simulated runs: the tick -> simulated-ns clock the
recorder and the live view stamp with, and the wall-time table kept beside it
(see :mod:`controller.peers.recorder_peer` for what goes where)."""

from __future__ import annotations

import array
import io
import threading

import numpy as np

#: topics whose envelope sequence number is the world's tick
TICKED = frozenset(
    {
        "camera/wide/image",
        "camera/omni/image",
        "vision/goal",
        "wheels/command",
        "wheels/state",
        "sim/pose",
        "clock",
        "learner/activations",
    }
)

#: the row type of the wall-time table (attachment ``reader.WALL_TIMES_NAME``)
WALL_TIMES_DTYPE = np.dtype(
    [("channel", "<u2"), ("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8")]
)


#: a message of a ticked topic more than this many ticks from the last clock gets the
#: latest robot time instead of its own: a hostile or corrupt sequence number must not
#: throw the log's time axis years ahead (or past MCAP's u64)
MAX_TICK_SKEW = 1000
#: the latest time a log may hold, ns (well inside MCAP's u64)
_MAX_NS = 1 << 62


class RobotClock:
    """Robot time (ns) of a message from its topic and sequence number (see the module
    docstring). ``on_clock`` anchors tick -> simulated ns; thread-safe. A clock whose
    simulated time is not its tick's (within ten periods), or a ticked message whose
    sequence number is more than :data:`MAX_TICK_SKEW` ticks from the anchor, does not
    move the time axis: the message gets the latest time so far."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = int(period_ns)
        self._anchor = (0, 0)  # (tick, sim ns): tick 0 is robot time 0 until a clock says
        self.latest = 0
        self.refused = 0  # clocks and sequence numbers not believed
        self._lock = threading.Lock()

    def on_clock(self, tick: int, sim_time_ns: int) -> None:
        tick, sim_ns = int(tick), int(sim_time_ns)
        with self._lock:
            plausible = (
                0 <= sim_ns < _MAX_NS and abs(sim_ns - tick * self.period_ns) <= 10 * self.period_ns
            )
            if plausible:
                self._anchor = (tick, sim_ns)
            else:
                self.refused += 1

    def of(self, topic: str | None, seq: int) -> int:
        with self._lock:
            t = self.latest
            if topic in TICKED:
                tick0, t0 = self._anchor
                if abs(int(seq) - tick0) <= MAX_TICK_SKEW:
                    t = min(_MAX_NS, max(0, t0 + (int(seq) - tick0) * self.period_ns))
                else:
                    self.refused += 1
            self.latest = max(self.latest, t)
            return t


class WallTable:
    """The wall times of every message written, appended from the bus threads."""

    def __init__(self) -> None:
        self._cols = [array.array("Q") for _ in range(4)]
        self._lock = threading.Lock()
        self.first_ns: int | None = None
        self.last_ns: int | None = None

    def add(self, channel: int, seq: int, log_ns: int, publish_ns: int) -> None:
        with self._lock:
            for col, v in zip(self._cols, (channel, seq, log_ns, publish_ns), strict=True):
                col.append(v)
            self.first_ns = log_ns if self.first_ns is None else self.first_ns
            self.last_ns = log_ns

    def npy(self) -> bytes:
        with self._lock:
            t = np.zeros(len(self._cols[0]), dtype=WALL_TIMES_DTYPE)
            for name, col in zip(WALL_TIMES_DTYPE.names or (), self._cols, strict=True):
                t[name] = np.frombuffer(col, dtype=np.uint64) if len(col) else 0
        buf = io.BytesIO()
        np.save(buf, t, allow_pickle=False)
        return buf.getvalue()


def time_record(robot_time: bool, clock: RobotClock, walls: WallTable) -> dict[str, str]:
    """The ``strata.time`` metadata record: the time base and both clocks' spans."""
    rec = {"time_base": "robot" if robot_time else "wall"}
    if robot_time:
        rec["robot_end_ns"] = str(clock.latest)
        rec["period_ns"] = str(clock.period_ns)
    if walls.first_ns is not None and walls.last_ns is not None:
        rec["wall_start_ns"] = str(walls.first_ns)
        rec["wall_end_ns"] = str(walls.last_ns)
        rec["wall_duration_s"] = f"{(walls.last_ns - walls.first_ns) / 1e9:.6f}"
    return rec
