"""A minimal Foxglove WebSocket client (the ``websockets`` package), for the tests: the
protocol as Foxglove speaks it, so the test cannot pass on our own reading of it."""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # server -> client binary opcode: subscription id u32, timestamp u64


@dataclass
class Received:
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)  # topic -> advertised
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)  # (ts, bytes)
    subprotocol: str | None = None


def decoder(channel: dict[str, Any]) -> Any:
    """The protobuf class of an advertised channel, built from the schema it advertised."""
    assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf"
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


async def _fetch(url: str, topics: list[str], n_each: int, timeout_s: float) -> Received:
    out = Received()
    deadline = time.monotonic() + timeout_s
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        out.subprotocol = ws.subprotocol
        subs: dict[int, str] = {}
        while time.monotonic() < deadline:
            left = deadline - time.monotonic()
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=max(0.01, left))
            except TimeoutError:
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    for ch in msg["channels"]:
                        out.channels[ch["topic"]] = ch
                    new = [t for t in topics if t in out.channels and t not in subs.values()]
                    if new:
                        req = []
                        for t in new:
                            sid = len(subs) + 1
                            subs[sid] = t
                            out.messages[t] = []
                            req.append({"id": sid, "channelId": out.channels[t]["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": req}))
                continue
            if frame[0] == MESSAGE_DATA:
                sid, ts = struct.unpack_from("<IQ", frame, 1)
                if sid in subs:
                    out.messages[subs[sid]].append((ts, bytes(frame[13:])))
            if len(subs) == len(topics) and all(len(out.messages[t]) >= n_each for t in topics):
                break
    return out


def fetch(url: str, topics: list[str], n_each: int = 5, timeout_s: float = 30.0) -> Received:
    """Connect, subscribe to ``topics`` once advertised, gather ``n_each`` messages of
    each (or until ``timeout_s``)."""
    return asyncio.run(_fetch(url, topics, n_each, timeout_s))


def connect_retrying(url: str, timeout_s: float) -> None:
    """Wait until something accepts a Foxglove WebSocket connection on ``url``."""

    async def once() -> None:
        async with websockets.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=2):
            pass

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            asyncio.run(once())
            return
        except (OSError, websockets.WebSocketException, TimeoutError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.3)
