"""The recorder: every message on ``strata/**`` into one MCAP file.

One channel per key expression, under the payload's schema (schemaless for a key
that is not one of ours: it is still kept). The bytes written are the bytes that
crossed the wire; MCAP's ``sequence`` and ``publish_time`` come from the envelope,
``log_time`` is when the recorder received the message. SIGINT / SIGTERM finish the
file; what could not be written is counted and reported on exit.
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
from controller.mcaplog.writer import LogWriter

log = logging.getLogger(__name__)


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
    with LogWriter(path, config=cfg, seed=cfg.seed) as writer, node:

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
            parsed = messages.split_key(str(sample.key_expr))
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
            writer.write(
                channel_for(str(sample.key_expr)),
                sample.payload.to_bytes(),
                log_time_ns=now,
                publish_time_ns=stamp,
                sequence=seq & 0xFFFFFFFF,
            )

        node.subscribe_raw("strata/**", on_sample)
        node.announce()
        log.info("recorder: writing %s", path)
        node.stop.wait()
        # the Counter itself: the report is written when the session has closed
        node.report.update(heard=heard, channels=len(channels), out=str(path))
    stats = writer.stats()
    log.info(
        "recorder: %s finished; %s; heard %s",
        path,
        json.dumps(dataclasses.asdict(stats)),
        json.dumps(heard),
    )
    return 0
