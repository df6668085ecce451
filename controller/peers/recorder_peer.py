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
from pathlib import Path
from typing import Any

import zenoh

from controller import messages
from controller.bus import BusOptions, Node
from controller.mcaplog.writer import LogWriter

log = logging.getLogger(__name__)


def run(cfg: dict[str, Any], bus: BusOptions, *, out: str) -> int:
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    node = Node("recorder", cfg["robot"]["id"], bus)
    node.install_signal_handlers()
    channels: dict[str, int] = {}
    lock = threading.Lock()
    no_envelope = 0
    with LogWriter(path, config=cfg, seed=cfg["seed"]) as writer, node:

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
                            ch = writer.add_channel(key_expr, s.name, s.encoding, s.data,
                                                    s.message_encoding)
                        channels[key_expr] = ch
            return ch

        def on_sample(sample: zenoh.Sample) -> None:
            nonlocal no_envelope
            now = time.time_ns()
            att = sample.attachment
            try:
                seq, stamp = messages.unpack_envelope(None if att is None else att.to_bytes())
            except messages.MessageError:
                seq, stamp = 0, now
                no_envelope += 1
            writer.write(channel_for(str(sample.key_expr)), sample.payload.to_bytes(),
                         log_time_ns=now, publish_time_ns=stamp, sequence=seq & 0xFFFFFFFF)

        node.subscribe_raw("strata/**", on_sample)
        node.announce()
        log.info("recorder: writing %s", path)
        node.stop.wait()
        node.report.update(no_envelope=no_envelope, channels=len(channels), out=str(path))
    stats = writer.stats()
    log.info("recorder: %s finished; %s; %d messages without envelope", path,
             json.dumps(dataclasses.asdict(stats)), no_envelope)
    return 0
