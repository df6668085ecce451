"""The live view: every message on ``strata/**`` served to Foxglove over WebSocket.

A Foxglove WebSocket server (the ``foxglove-sdk`` package, protocol
``foxglove.sdk.v1``) republishes each key expression as a channel of the same name,
under the recorder's protobuf schema (:func:`controller.messages.schema_of`), with the
payload bytes exactly as they crossed the wire: what Foxglove shows live is what a log
holds, and one layout (``deploy/foxglove/strata-layout.json``) serves both. A key that
is not one of ours (or of another robot's topics) is counted and not served.

Message times follow the recorder's (:mod:`controller.mcaplog.timebase`): robot time
in the simulator, wall time (the envelope's stamp) on hardware. Robot time is each
robot's own: a run of several robots (``strata run --robots N``) has one clock per
robot id, as the recorder has, since robots in lockstep never wait for each other.

The bus is never stalled by a viewer: a message goes into each subscribed client's
queue of ``backlog`` messages without waiting; a client too slow to drain it loses
the oldest (the SDK's behaviour; the peer counts what it hands over, not what each
client gets). Binds to 127.0.0.1 by default: open it to a network on purpose only.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from typing import Any

import zenoh

from controller import messages
from controller.mcaplog.timebase import RobotClock
from hal.errors import StrataError

log = logging.getLogger(__name__)

#: the default port, as Foxglove's "Open connection" suggests it
DEFAULT_PORT = 8765
#: messages queued per client before its oldest are dropped (about 2 s of a 30 Hz run:
#: 8 channels x 30 Hz x 2 s, so a hiccup is absorbed and a stalled client costs little)
DEFAULT_BACKLOG = 512
#: robots served at most (robot ids seen on the bus, first come, never forgotten); a
#: message of one more robot is counted as refused (``robots``), so a peer inventing
#: ids cannot grow the view without bound (though 64 invented ids first would keep a
#: later real robot out: restart the view)
MAX_ROBOTS = 64


class ViewError(StrataError):
    """The view's server cannot start (the port is taken, the SDK is missing)."""


class LiveView:
    """The Foxglove server and one channel per key expression; :meth:`on_sample` is the
    raw bus callback (any thread)."""

    def __init__(
        self,
        robot: str,
        *,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        robot_time: bool = True,
        period_ns: int = 33_333_333,
        backlog: int = DEFAULT_BACKLOG,
    ) -> None:
        try:
            import foxglove
        except ImportError as e:  # a dependency, but say what to do if it is missing
            raise ViewError(
                f"the live view needs foxglove-sdk: pip install foxglove-sdk ({e})"
            ) from None
        self._fg = foxglove
        self.robot = robot
        self.robot_time = robot_time
        self.period_ns = int(period_ns)
        #: robot id -> its clock (robot time); :attr:`clock` is ``robot``'s
        self.clocks: dict[str, RobotClock] = {robot: RobotClock(period_ns)}
        self.clock = self.clocks[robot]
        self.ctx = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=f"strata {robot}",
                host=host,
                port=port,
                context=self.ctx,
                message_backlog_size=backlog,
            )
        except Exception as e:  # the SDK raises its own error type for a taken port
            raise ViewError(f"cannot serve the live view on {host}:{port}: {e}") from None
        self.host = host
        self.port = int(self.server.port)
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.served: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        #: set when the first of our messages arrives (the bus is really flowing)
        self.receiving = threading.Event()

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _channel(self, key: str, topic: str) -> Any:
        ch = self._channels.get(key)
        if ch is None:
            with self._lock:
                ch = self._channels.get(key)
                if ch is None:
                    s = messages.schema_of(messages.TOPICS[topic])
                    schema = self._fg.Schema(name=s.name, encoding=s.encoding, data=s.data)
                    ch = self._fg.Channel(
                        key, schema=schema, message_encoding=s.message_encoding, context=self.ctx
                    )
                    self._channels[key] = ch
        return ch

    def on_sample(self, sample: zenoh.Sample) -> None:
        now = time.time_ns()
        key = str(sample.key_expr)
        parsed = messages.split_key(key)
        if parsed is None or parsed[1] not in messages.TOPICS:
            self.refused["foreign"] += 1
            return
        att = sample.attachment
        try:
            seq, stamp = messages.unpack_envelope(None if att is None else att.to_bytes())
        except messages.MessageError:
            seq, stamp = 0, now
        data = sample.payload.to_bytes()
        clock = self._clock(parsed[0])  # in either time base: it bounds the robots served
        if clock is None:
            self.refused["robots"] += 1
            return
        if self.robot_time:
            if parsed[1] == "clock":
                try:
                    c = messages.decode("clock", data)
                    clock.on_clock(int(c.tick), int(c.sim_time_ns))
                except messages.MessageError:
                    pass
            t = clock.of(parsed[1], seq)
        else:
            t = stamp
        # never blocks: the SDK queues per client and drops a slow client's oldest
        self._channel(key, parsed[1]).log(data, log_time=t)
        self.served[parsed[1]] += 1
        self.receiving.set()

    def _clock(self, robot: str) -> RobotClock | None:
        """``robot``'s clock, made on its first message (None past :data:`MAX_ROBOTS`)."""
        c = self.clocks.get(robot)
        if c is None:
            with self._lock:
                c = self.clocks.get(robot)
                if c is None and len(self.clocks) < MAX_ROBOTS:
                    c = self.clocks[robot] = RobotClock(self.period_ns)
        return c

    def stop(self) -> None:
        self.server.stop()
