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

import dataclasses
import json
import logging
import threading
import time
from collections import Counter
from pathlib import Path

import zenoh

from controller import messages
from controller.bus import BusOptions, Node
from controller.config import StrataConfig
from controller.mcaplog.reader import WALL_TIMES_NAME
from controller.mcaplog.timebase import RobotClock, WallTable, time_record
from controller.mcaplog.writer import TIME_METADATA_NAME, LogWriter
from controller.peers.fleet_parts import ROBOTS_METADATA_NAME, announce_for

log = logging.getLogger(__name__)


def run(cfg: StrataConfig, bus: BusOptions, *, out: str, robots: list[str] | None = None) -> int:
    """Record until SIGINT / SIGTERM. ``robots``: the run's robots (default the config's
    one), each on its own robot clock (their worlds tick apart); their messages are
    "ours", any other robot's "other_robot"."""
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
    fleet = list(robots or [str(cfg.robot.id)])
    clocks = {r: RobotClock(round(float(cfg.hal.period_s) * 1e9)) for r in fleet}
    clock = clocks[fleet[0]]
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
                    if parsed[0] in clocks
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
                rc = clocks.get(parsed[0]) if parsed else None
                topic = parsed[1] if parsed and rc is not None else None
                rc = rc or clock  # another robot's or a foreign key: robot 0's latest time
                if topic == "clock":
                    try:
                        c = messages.decode("clock", data)
                        rc.on_clock(int(c.tick), int(c.sim_time_ns))
                    except messages.MessageError:
                        pass  # kept as bytes; the ticks go on from the last good clock
                t = rc.of(topic, seq)
                if writer.write(ch, data, log_time_ns=t, publish_time_ns=t, sequence=seq32):
                    walls.add(ch, seq32, now, stamp)

            node.subscribe_raw("strata/**", on_sample)
            with announce_for(node, fleet):
                log.info("recorder: writing %s (%s time)", path, "robot" if robot_time else "wall")
                node.stop.wait()
            # the Counter itself: the report is written when the session has closed
            node.report.update(heard=heard, channels=len(channels), out=str(path))
            # clocks and sequence numbers the robot clocks did not believe (hostile or
            # far off: their messages were logged at the last good time)
            refused = {r: c.refused for r, c in clocks.items() if c.refused}
            node.report["clock_refused"] = refused
            if refused:
                log.warning(
                    "recorder: robot clock refused %s (logged at the last good time)", refused
                )
        # the session is closed: nothing more arrives; both clocks' spans, then the file ends
        if robot_time:
            writer.add_attachment(
                WALL_TIMES_NAME, "application/x-npy", walls.npy(), create_time_ns=time.time_ns()
            )
        # several robots: the log's robot time runs to the furthest robot's
        last = max(clocks.values(), key=lambda c: c.latest)
        writer.add_metadata(TIME_METADATA_NAME, time_record(robot_time, last, walls))
        if len(fleet) > 1:
            writer.add_metadata(ROBOTS_METADATA_NAME, {"robots": ",".join(fleet)})
    stats = writer.stats()
    log.info(
        "recorder: %s finished; %s; heard %s",
        path,
        json.dumps(dataclasses.asdict(stats)),
        json.dumps(heard),
    )
    return 0
