"""The recorder: every message on ``strata/**`` into one MCAP file.

One channel per key expression, under the payload's schema (schemaless for a key
that is not one of ours: it is still kept). The bytes written are the bytes that
crossed the wire; MCAP's ``sequence`` comes from the envelope. SIGINT / SIGTERM finish
the file; what could not be written is counted and reported on exit.

Times. On a real robot (``hal.backend`` not ``sim``) ``publish_time`` is the
envelope's stamp and ``log_time`` when the recorder received the message, both Unix
ns (``time_base`` ``"wall"`` in the ``strata.run`` metadata). In the simulator both
are *robot time*, the simulated clock's ns (``time_base`` ``"robot"``), so a log
plays in Foxglove at the robot's pace and rates come out per robot second: a message
of tick k (images, vision, commands, wheel state, pose, clock, activations: their
sequence number is the tick) gets tick k's time, from the last ``clock`` heard plus
whole periods; any other message the latest robot time so far. The wall times are
kept beside them: every payload's own ``stamp_ns`` field, and the attachment
``strata.wall_times`` (a ``.npy`` table, one row per message: channel id, sequence,
wall log and publish time in ns; ``controller.mcaplog.reader.wall_times`` reads it by
topic and sequence) written when the file is finished. The
``strata.time`` metadata record, also written then, gives both clocks' spans.
"""

from __future__ import annotations

import array
import dataclasses
import io
import json
import logging
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import zenoh

from controller import messages
from controller.bus import BusOptions, Node
from controller.config import StrataConfig
from controller.mcaplog.reader import WALL_TIMES_NAME
from controller.mcaplog.writer import TIME_METADATA_NAME, LogWriter

log = logging.getLogger(__name__)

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


class RobotClock:
    """Robot time (ns) of a message from its topic and sequence number (see the module
    docstring). ``on_clock`` anchors tick -> simulated ns; thread-safe."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = int(period_ns)
        self._anchor = (0, 0)  # (tick, sim ns): tick 0 is robot time 0 until a clock says
        self.latest = 0
        self._lock = threading.Lock()

    def on_clock(self, tick: int, sim_time_ns: int) -> None:
        with self._lock:
            self._anchor = (int(tick), int(sim_time_ns))

    def of(self, topic: str | None, seq: int) -> int:
        with self._lock:
            if topic in TICKED:
                tick0, t0 = self._anchor
                t = max(0, t0 + (int(seq) - tick0) * self.period_ns)
            else:
                t = self.latest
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


def run(cfg: StrataConfig, bus: BusOptions, *, out: str) -> int:
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    node = Node("recorder", cfg.robot.id, bus)
    node.install_signal_handlers()
    channels: dict[str, int] = {}
    lock = threading.Lock()
    # what was heard: "ours" (this robot's topics), "other_robot", "foreign" (a key
    # that is no Strata topic), "no_envelope" (no or malformed envelope: kept anyway)
    heard: Counter[str] = Counter()
    robot_time = cfg.hal.backend == "sim"
    clock = RobotClock(round(float(cfg.hal.period_s) * 1e9))
    walls = WallTable()
    with LogWriter(
        path, config=cfg, seed=cfg.seed, time_base="robot" if robot_time else "wall"
    ) as writer:
        with node:

            def channel_for(key_expr: str) -> int:
                ch = channels.get(key_expr)
                if ch is None:
                    with lock:
                        ch = channels.get(key_expr)
                        if ch is None:
                            parsed = messages.split_key(key_expr)
                            if parsed is None:
                                ch = writer.add_channel(key_expr, "", "", b"", "")
                            else:
                                s = messages.schema_of(messages.TOPICS[parsed[1]])
                                ch = writer.add_channel(
                                    key_expr, s.name, s.encoding, s.data, s.message_encoding
                                )
                            channels[key_expr] = ch
                return ch

            def on_sample(sample: zenoh.Sample) -> None:
                now = time.time_ns()
                att = sample.attachment
                key = str(sample.key_expr)
                parsed = messages.split_key(key)
                kind = (
                    "foreign"
                    if parsed is None
                    else "ours"
                    if parsed[0] == node.robot
                    else "other_robot"
                )
                try:
                    seq, stamp = messages.unpack_envelope(None if att is None else att.to_bytes())
                except messages.MessageError:
                    seq, stamp = 0, now
                    kind = "no_envelope"
                with lock:
                    heard[kind] += 1
                data = sample.payload.to_bytes()
                ch = channel_for(key)
                seq32 = seq & 0xFFFFFFFF
                if not robot_time:
                    writer.write(ch, data, log_time_ns=now, publish_time_ns=stamp, sequence=seq32)
                    return
                topic = parsed[1] if parsed and parsed[0] == node.robot else None
                if topic == "clock":
                    try:
                        c = messages.decode("clock", data)
                        clock.on_clock(int(c.tick), int(c.sim_time_ns))
                    except messages.MessageError:
                        pass  # kept as bytes; the ticks go on from the last good clock
                t = clock.of(topic, seq)
                if writer.write(ch, data, log_time_ns=t, publish_time_ns=t, sequence=seq32):
                    walls.add(ch, seq32, now, stamp)

            node.subscribe_raw("strata/**", on_sample)
            node.announce()
            log.info("recorder: writing %s (%s time)", path, "robot" if robot_time else "wall")
            node.stop.wait()
            # the Counter itself: the report is written when the session has closed
            node.report.update(heard=heard, channels=len(channels), out=str(path))
        # the session is closed: nothing more arrives; both clocks' spans, then the file ends
        if robot_time:
            writer.add_attachment(
                WALL_TIMES_NAME, "application/x-npy", walls.npy(), create_time_ns=time.time_ns()
            )
        writer.add_metadata(TIME_METADATA_NAME, _time_record(robot_time, clock, walls))
    stats = writer.stats()
    log.info(
        "recorder: %s finished; %s; heard %s",
        path,
        json.dumps(dataclasses.asdict(stats)),
        json.dumps(heard),
    )
    return 0


def _time_record(robot_time: bool, clock: RobotClock, walls: WallTable) -> dict[str, str]:
    rec = {"time_base": "robot" if robot_time else "wall"}
    if robot_time:
        rec["robot_end_ns"] = str(clock.latest)
        rec["period_ns"] = str(clock.period_ns)
    if walls.first_ns is not None and walls.last_ns is not None:
        rec["wall_start_ns"] = str(walls.first_ns)
        rec["wall_end_ns"] = str(walls.last_ns)
        rec["wall_duration_s"] = f"{(walls.last_ns - walls.first_ns) / 1e9:.6f}"
    return rec
