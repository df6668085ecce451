"""``strata log replay``: put a recorded log back on the Zenoh bus.

Every message goes out on its channel's original key expression with the payload
bytes exactly as recorded, and with the 16-byte envelope attachment rebuilt from the
MCAP record: ``sequence`` as the sequence number, ``publish_time`` as the stamp (ns).
A peer listening to a replay therefore sees what it would have seen in the run
(lockstep peers such as vision pair frames by sequence = tick).

Timing: messages go out in log-time order, spaced as they were recorded (``log_time``:
the recorder's receive time in a wall-time log, robot time in a simulated run's log, so
that one replays at the robot's pace, not at the simulator's) divided by ``rate``; or with ``fast=True`` back to back,
as fast as the subscribers take them: publishers use congestion control BLOCK and
reliable delivery, so a slow subscriber slows the replay down instead of losing
messages. Before the first put the replay waits (up to ``wait_s``) until every
replayed key has a matching subscriber, so nothing is lost at the start; after the
last put it lingers (``linger_s``) so a subscriber that is behind can drain before the
session closes (closing loses what is still in flight).

Caveat for ``fast``: zenoh-python runs each subscriber's callbacks on its own thread
behind its own queue, so a peer with one subscriber per topic (the vision peer has
one per camera) can see the topics drift apart by tens of messages when replayed back
to back; the vision peer's pairing window (30 ticks) then drops frames. A timed
replay (``rate``, 8x was fine on this machine) keeps them together, as does a peer
subscribing once with a wildcard.

A gap between two messages longer than ``max_gap_s`` (default 5 s of wall time) is cut
to it, counted and logged: a log whose stamps jump (a paused run, a damaged file) does
not leave the replay waiting for years.

Only ``publish_time`` and ``sequence`` travel with a replayed message; the receiving
peers stamp their own outputs as usual. A robot-time log's stamps are robot time, so
its replay carries them (what a lockstep peer pairs by, the sequence, is the same in
both); the recorded wall times are in the log (``reader.wall_times``).
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from controller import messages
from controller.bus import BusOptions, zenoh_config
from controller.mcaplog.errors import ReplayError
from controller.mcaplog.reader import channel_counts, iter_raw, time_base
from controller.progress import Progress

log = logging.getLogger(__name__)

#: the longest wait between two messages of a timed replay, s (``max_gap_s``)
DEFAULT_MAX_GAP_S = 5.0


@dataclass
class ReplayReport:
    """What a replay did. Times in seconds."""

    path: Path
    #: key expression -> messages put
    sent: dict[str, int] = field(default_factory=dict)
    #: log time between the first and the last replayed message, s
    log_span_s: float = 0.0
    #: what the log's times count: "robot" (a simulated run) or "wall"
    time_base: str = "wall"
    #: wall time from the first put to the last, s
    wall_s: float = 0.0
    #: None for ``fast``
    rate: float | None = 1.0
    #: timed replay: the latest a put went out after its scheduled time, s
    max_late_s: float = 0.0
    #: keys that had no matching subscriber when the replay started
    unmatched: list[str] = field(default_factory=list)
    #: True if ``stop`` ended the replay before the log's end
    stopped: bool = False
    #: timed replay: gaps between consecutive messages cut to ``max_gap_s``
    gaps_capped: int = 0
    #: log time those cuts skipped, s
    gap_skipped_s: float = 0.0

    @property
    def messages(self) -> int:
        return sum(self.sent.values())

    def summary(self) -> str:
        pace = "fast" if self.rate is None else f"rate {self.rate:g}"
        rate = self.messages / self.wall_s if self.wall_s > 0 else float("nan")
        lines = [
            f"replayed {self.messages} messages on {len(self.sent)} topics from "
            f"{self.path.name} ({pace}): {self.log_span_s:.2f} s of {self.time_base} time in "
            f"{self.wall_s:.2f} s wall ({rate:.0f} msg/s)"
            + ("; STOPPED before the end" if self.stopped else "")
        ]
        lines += [f"  {k}: {n}" for k, n in sorted(self.sent.items())]
        if self.rate is not None:
            lines.append(f"  latest put behind schedule: {self.max_late_s * 1e3:.1f} ms")
        if self.gaps_capped:
            lines.append(
                f"  {self.gaps_capped} gap(s) longer than the maximum wait cut short "
                f"({self.gap_skipped_s:.3g} s of log time not waited for)"
            )
        if self.unmatched:
            lines.append("  no subscriber when the replay started: " + ", ".join(self.unmatched))
        return "\n".join(lines)


def select_topics(available: Iterable[str], wanted: Iterable[str] | None) -> list[str]:
    """The log's key expressions to replay. ``wanted`` entries are full key expressions
    (``strata/r0/camera/wide/image``) or Strata topic names (``camera/wide/image``, any
    robot); None means every channel of the log.

    Raises:
        ReplayError: an entry matches none of the log's channels.
    """
    keys = sorted(set(available))
    if wanted is None:
        return keys
    if isinstance(wanted, str):  # one topic given bare, not a string to iterate
        wanted = [wanted]
    chosen: list[str] = []
    for w in wanted:
        w = w.strip().strip("/")
        hits = [k for k in keys if k == w or (messages.split_key(k) or ("", ""))[1] == w]
        if not hits:
            raise ReplayError(f"topic {w!r} is not in the log; it has: {', '.join(keys)}")
        chosen += [h for h in hits if h not in chosen]
    return chosen


def _wait_matched(
    pubs: dict[str, zenoh.Publisher], wait_s: float, stop: threading.Event
) -> list[str]:
    deadline = time.monotonic() + wait_s
    while not stop.is_set():
        missing = [k for k, p in pubs.items() if not p.matching_status.matching]
        if not missing or time.monotonic() >= deadline:
            return missing
        time.sleep(0.02)
    return []


def replay(
    path: str | os.PathLike[str],
    bus: BusOptions,
    *,
    rate: float = 1.0,
    fast: bool = False,
    topics: Iterable[str] | None = None,
    wait_s: float = 10.0,
    linger_s: float = 1.0,
    progress: bool = False,
    stop: threading.Event | None = None,
    max_gap_s: float | None = DEFAULT_MAX_GAP_S,
) -> ReplayReport:
    """Republish the messages of a finished log onto Zenoh; returns when all are out.

    Args:
        path: a finished MCAP log (an unfinished one: ``strata log recover`` first).
        bus: where the replaying session listens / connects (loopback by default).
        rate: playback speed, > 0 (2.0: twice as fast as recorded). Ignored if ``fast``.
        fast: back to back, throttled only by the subscribers (congestion control BLOCK).
        topics: key expressions or Strata topic names to replay (None: all channels).
        wait_s: how long to wait for a subscriber on every replayed key before the first
            put; keys still without one are listed in the report (and logged), and the
            replay goes on.
        linger_s: time after the last put before the session closes. Closing a Zenoh
            session can lose what is still in flight to a subscriber that is behind
            (seen on loopback with a slow subscriber), so give a slow one time to drain.
        progress: a progress bar / line on stderr.
        stop: set it to end the replay early (the report says ``stopped``).
        max_gap_s: the longest wall-clock wait between two messages of a timed replay,
            s (None: no limit). A longer gap in the log (a paused run, or a damaged or
            hostile log whose stamps jump by years: 2**62 ns is 146 years) is cut to
            this, counted in the report and logged; the messages after it keep their
            spacing. Ignored if ``fast``.

    Raises:
        ReplayError: unknown topic, bad rate. LogTruncatedError, LogFormatError,
        LogFileError: see :mod:`controller.mcaplog.errors`.
    """
    p = Path(path)
    if not fast and not (isinstance(rate, int | float) and math.isfinite(rate) and rate > 0):
        raise ReplayError(f"replay rate must be a finite number > 0, got {rate!r}")
    if max_gap_s is not None and not (
        isinstance(max_gap_s, int | float) and math.isfinite(max_gap_s) and max_gap_s >= 0
    ):
        raise ReplayError(f"max_gap_s must be a finite number >= 0 s or None, got {max_gap_s!r}")
    counts = channel_counts(p)
    keys = select_topics(counts, topics)
    total = sum(counts[k] for k in keys)
    stop = stop or threading.Event()
    report = ReplayReport(p, {k: 0 for k in keys}, rate=None if fast else float(rate))
    report.time_base = time_base(p)
    session = zenoh.open(zenoh_config(bus))
    try:
        pubs = {
            k: session.declare_publisher(
                k,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
            )
            for k in keys
        }
        if wait_s > 0:
            report.unmatched = _wait_matched(pubs, wait_s, stop)
            if report.unmatched:
                log.warning(
                    "replay: no subscriber after %.1f s on %s; replaying anyway",
                    wait_s,
                    ", ".join(report.unmatched),
                )
        bar = Progress(total, "msgs", label="replay ", enabled=progress)
        sent = Counter[str]()
        first_log = last_log = None
        t0 = time.monotonic()
        skipped_ns = 0  # log time cut out of over-long gaps
        n = 0
        for m in iter_raw(p, keys):
            if stop.is_set():
                report.stopped = True
                break
            if first_log is None:
                first_log, t0 = m.log_time_ns, time.monotonic()
            if not fast and last_log is not None and max_gap_s is not None:
                gap_ns = m.log_time_ns - last_log
                if gap_ns / 1e9 / rate > max_gap_s:
                    cut = gap_ns - round(max_gap_s * rate * 1e9)
                    skipped_ns += cut
                    report.gaps_capped += 1
                    log.warning(
                        "replay: a %.3g s gap in the log before %s at log time %d ns; "
                        "waiting %.3g s instead (max_gap_s)",
                        gap_ns / 1e9,
                        m.topic,
                        m.log_time_ns,
                        max_gap_s,
                    )
            last_log = m.log_time_ns
            if not fast:
                due = t0 + (m.log_time_ns - first_log - skipped_ns) / 1e9 / rate
                ahead = due - time.monotonic()
                if ahead > 0:
                    # wake for stop, too: a long gap in a slow replay must stay interruptible
                    stop.wait(ahead)
                    if stop.is_set():
                        report.stopped = True
                        break
                else:
                    report.max_late_s = max(report.max_late_s, -ahead)
            pubs[m.topic].put(
                m.data, attachment=messages.pack_envelope(m.sequence, m.publish_time_ns)
            )
            sent[m.topic] += 1
            n += 1
            if n % 64 == 0:
                bar.update(n)
        report.wall_s = time.monotonic() - t0 if first_log is not None else 0.0
        bar.update(n)
        bar.close()
        report.sent.update(sent)
        if first_log is not None and last_log is not None:
            report.log_span_s = (last_log - first_log) / 1e9
        report.gap_skipped_s = skipped_ns / 1e9
        if linger_s > 0:
            time.sleep(linger_s)
    finally:
        session.close()
    log.info("%s", report.summary())
    return report


__all__ = ["DEFAULT_MAX_GAP_S", "ReplayReport", "replay", "select_topics"]
