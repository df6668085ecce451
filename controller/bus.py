"""Zenoh for Strata's peers: one config builder, one peer base class.

Default bus: peer mode, each peer listening on its own tcp/127.0.0.1 port and
connecting to the others' (``strata run`` picks free ports), multicast scouting off,
so nothing leaves this machine. A user may pass their own json5 file instead.

:class:`Node` is the thin shell around a session that every peer shares: it declares
the peer's liveliness token, stamps every put with the envelope (sequence number and
time), decodes and checks every received payload, and counts what it drops by
reason instead of crashing. Sessions are always closed explicitly (a process with an
open session can hang at exit).

Over 400 lines: :class:`Node` is the one place every received sample is checked
(envelope, key, type tag, stamp, signature) and counted; its checks stay with it.
"""

from __future__ import annotations

import json
import logging
import os
import random
import signal
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from google.protobuf.message import Message
from google.protobuf.unknown_fields import UnknownFieldSet

from controller import messages, signing
from controller.messages import MessageError
from hal.errors import ConfigError

log = logging.getLogger(__name__)


def _ephemeral_range() -> tuple[int, int]:
    """The kernel's range for outgoing connections' source ports (Linux), or IANA's."""
    try:
        lo, hi = (
            int(x) for x in Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()
        )
        return lo, hi
    except (OSError, ValueError):
        return 49152, 65535


#: ports handed out by free_port in this process (never twice)
_GIVEN: set[int] = set()


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago, below the ephemeral range:
    a port from bind(("127.0.0.1", 0)) lies inside it, where another peer's outgoing
    connection can take it as its source port before our listener binds (a demo phase
    failed so: "Address already in use"). Never the same port twice in one process."""
    lo, _hi = _ephemeral_range()
    first, last = 20000, lo - 1
    rng = random.Random()
    for _ in range(200 if last > first else 0):
        port = rng.randint(first, last)
        if port in _GIVEN:
            continue
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        _GIVEN.add(port)
        return port
    with socket.socket() as s:  # no room below the range: the kernel's choice
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    _GIVEN.add(port)
    return port


def loopback_endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


@dataclass
class BusOptions:
    """Where a peer listens and whom it connects to (Zenoh endpoint strings)."""

    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    config_file: str = ""
    #: a key file (controller.signing): commands signed / verified; empty: unsigned.
    #: From STRATA_KEY_FILE by default, so `strata run`'s peers inherit it.
    key_file: str = field(default_factory=lambda: os.environ.get("STRATA_KEY_FILE", ""))

    def to_args(self) -> list[str]:
        args: list[str] = []
        if self.listen:
            args += ["--listen", ",".join(self.listen)]
        if self.connect:
            args += ["--connect", ",".join(self.connect)]
        if self.config_file:
            args += ["--zenoh-config", self.config_file]
        return args


#: Zenoh's per-link cap, puts per second per key (see flood_caps), when turned on with
#: ``STRATA_FLOOD_CAP_HZ``: >= 10x the fastest lockstep tick measured (164 ticks/s).
#: Off by default: Zenoh drops any put that comes within 1/cap of the last one on the
#: link, and legitimate puts bunch after a stall (a 500/s command stream lost one, a
#: 30 Hz replay two frames, in CI at load), docs/security.md "Floods".
DEFAULT_FLOOD_CAP_HZ = 2000.0


def flood_cap_hz(bus: BusOptions) -> float:
    """The per-link cap a peer on ``bus`` applies: ``STRATA_FLOOD_CAP_HZ`` if set (0:
    off; :data:`DEFAULT_FLOOD_CAP_HZ` is the suggested rate), else none (with a config
    file its own ``downsampling`` holds, as in deploy/security)."""
    raw = os.environ.get("STRATA_FLOOD_CAP_HZ", "").strip()
    if not raw:
        return 0.0
    try:
        hz = float(raw)
    except ValueError:
        raise ConfigError(
            f"STRATA_FLOOD_CAP_HZ={raw!r}: expected puts per second, 0 for off"
        ) from None
    if not (hz >= 0 and hz < float("inf")):
        raise ConfigError(f"STRATA_FLOOD_CAP_HZ={raw!r}: expected a finite number >= 0")
    return hz


def zenoh_config(bus: BusOptions, robot: str = "*", capped: tuple[str, ...] = ()) -> zenoh.Config:
    """The Zenoh config of a peer: the user's json5 file if given, else the default
    loopback peer; ``listen`` / ``connect`` endpoints are added to either, and the
    flood cap of :func:`flood_cap_hz` on ``robot``'s ``capped`` topics (``*``: every
    robot's), the inputs this peer acts on (:data:`FLOOD_CAPPED`)."""
    if bus.config_file:
        path = Path(bus.config_file)
        if not path.is_file():
            raise ConfigError(f"zenoh config file not found: {path}")
        try:
            cfg = zenoh.Config.from_file(str(path))
        except Exception as exc:
            raise ConfigError(f"zenoh config {path} could not be loaded: {exc}") from None
    else:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        # Peers start in any order: retry connecting quickly instead of every second.
        cfg.insert_json5(
            "connect/retry",
            '{"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 1.5}',
        )
    cap = flood_cap_hz(bus)
    if cap > 0 and capped:
        cfg.insert_json5("downsampling", json.dumps(flood_caps(cap, robot, capped)))
    if bus.listen:
        cfg.insert_json5("listen/endpoints", json.dumps(bus.listen))
    if bus.connect:
        cfg.insert_json5("connect/endpoints", json.dumps(bus.connect))
    return cfg


#: by peer name, the inputs it acts on, which a flood from one link must not drown (as
#: the shipped deploy/security configs cap them). The others (recorder, view, doctor,
#: a test's probe) are not capped: they take every sample, a replay at full speed too.
FLOOD_CAPPED: dict[str, tuple[str, ...]] = {
    "hal": ("wheels/command",),
    "vision": ("camera/wide/image", "camera/omni/image"),
    "explorer": ("vision/goal",),
    "learner": ("vision/goal",),
}
ALL_CAPPED = ("wheels/command", "vision/goal", "camera/wide/image", "camera/omni/image")


def flood_caps(
    hz: float, robot: str = "*", topics: tuple[str, ...] = ALL_CAPPED
) -> list[dict[str, Any]]:
    """Zenoh's per-link ``downsampling`` of the inputs peers act on: on each link, a put
    on one of these keys less than ``1 / hz`` s after the last one let through is
    dropped in Rust, before Python sees it, so a flood from one peer costs its link at
    most ``hz`` callbacks a second per key. One rule per key: Zenoh keeps one clock
    per rule, so ``robot`` names the keys exactly (``*``, one clock for all robots).

    Lossless for the lockstep: a peer puts on one of these keys once per tick, and the
    next put on it waits for a whole round trip (the hal's step and render, vision,
    the controller), many times ``1 / hz``. Zenoh does not count what it drops here
    (this build has no ``stats`` feature); :meth:`Node.subscribe` counts it from the
    sender's sample numbers (``missed``) where the sender numbers them, as every
    Strata publisher does (docs/security.md, "Floods")."""
    rules = [{"key_expr": f"strata/{robot}/{t}", "freq": hz} for t in topics]
    return [{"flows": ["ingress"], "messages": ["put"], "rules": rules}]


Handler = Callable[[Any, int, int], None]  # (decoded message, seq, stamp_ns)

#: tag of the one-line JSON report every :class:`Node` logs when it closes
EXIT_REPORT = "strata-exit-report"


def parse_exit_reports(text: str) -> list[dict[str, Any]]:
    """Every exit report in a peer's log text, in order (see :meth:`Node.exit_report`)."""
    out = []
    for line in text.splitlines():
        _, tag, rest = line.partition(EXIT_REPORT + " ")
        if tag:
            try:
                out.append(json.loads(rest))
            except ValueError:
                log.debug("unparseable exit report: %r", line)
    return out


def _has_unknown_fields(msg: Message) -> bool:
    """True if ``msg`` or a message inside it carries fields its type does not have.

    Protobuf parses the bytes of another message type without complaint when the
    field numbers overlap: the mismatched fields land in the unknown-field set and
    the rest read as defaults (a ``VisionGoal`` parses as a ``WheelCommand`` with
    zero torques and a plausible tick). Every Strata peer is built from the same
    schema table, so unknown fields mean a wrong schema, not a newer peer.
    """
    if len(UnknownFieldSet(msg)):
        return True
    for fd, value in msg.ListFields():
        if fd.message_type is None:
            continue
        items = [value] if isinstance(value, Message) else value  # one or repeated
        if any(_has_unknown_fields(v) for v in items):
            return True
    return False


class SourceGaps:
    """Per sender, the puts it numbered (Zenoh's source info: publisher id, sample
    number) that never reached this subscriber: what Zenoh's flood cap on the link
    dropped, or the sender's own queue. Counted in order: a number at or below the
    last one seen is not a gap (a duplicate). A gap is counted at most ``MAX_GAP``
    (a sender could claim any number); at most ``MAX_SOURCES`` senders are followed
    (the oldest forgotten first), so a flood of made-up ids costs no memory."""

    MAX_SOURCES = 256
    MAX_GAP = 1_000_000

    def __init__(self) -> None:
        self._last: dict[str, int] = {}

    def missed(self, sample: zenoh.Sample) -> int:
        si = sample.source_info
        if si is None:
            return 0
        src, sn = repr(si.source_id), int(si.source_sn)
        last = self._last.get(src)
        if last is None:
            if len(self._last) >= self.MAX_SOURCES:
                self._last.pop(next(iter(self._last)), None)
            self._last[src] = sn
            return 0
        if sn <= last:
            return 0
        self._last[src] = sn
        return min(sn - last - 1, self.MAX_GAP)


class Publisher:
    """A declared publisher that stamps each put with the envelope."""

    def __init__(self, pub: zenoh.Publisher, topic: str, keys: signing.Keys | None = None) -> None:
        self._pub = pub
        self.topic = topic
        self.key_expr = str(pub.key_expr)
        self._tag = messages.type_tag(messages.TOPICS[topic]) if topic in messages.TOPICS else b""
        # Only what the hal verifies is signed (an HMAC per image would cost for nothing).
        self._keys = (
            keys if keys is not None and keys.signer and topic in signing.MAY_SEND else None
        )
        if self._keys is not None and self._keys.key(str(self._keys.signer), self.key_expr) is None:
            # said once, at the declaration, not by every put of the run
            raise ConfigError(
                f"key file {self._keys.path} holds no {self._keys.signer} key for "
                f"{self.key_expr} (a ROLE@ROBOT line of another robot only)"
            )
        self._seq = 0
        self.count = 0
        # Zenoh's source info: this publisher's id and a number per put, so a
        # subscriber counts the puts of ours it never got (Node.subscribe, ``missed``).
        self._id = pub.id

    def put(
        self, payload: bytes | Any, *, seq: int | None = None, stamp_ns: int | None = None
    ) -> int:
        """Publish ``payload`` (bytes or a protobuf message). ``seq`` defaults to this
        publisher's own counter; returns the sequence number used."""
        if not isinstance(payload, (bytes, bytearray, memoryview)):
            payload = payload.SerializeToString()
        if seq is None:
            seq = self._seq
        self._seq = seq + 1
        stamp = time.time_ns() if stamp_ns is None else int(stamp_ns)
        data = bytes(payload)
        if self._keys is not None:
            att = self._keys.sign(self.key_expr, seq, stamp, self._tag, data)
        else:
            att = messages.pack_envelope(seq, stamp, self._tag)
        self._pub.put(data, attachment=att, source_info=zenoh.SourceInfo(self._id, self.count))
        self.count += 1
        return seq

    @property
    def matched(self) -> bool:
        return bool(self._pub.matching_status.matching)


class Node:
    """A Strata peer's session: liveliness, stamped publishers, checked subscribers.

    Use as a context manager; ``stop`` is set by SIGINT / SIGTERM once
    :meth:`install_signal_handlers` is called, and by :meth:`request_stop`.
    """

    def __init__(self, name: str, robot: str, bus: BusOptions) -> None:
        self.name = name
        self.robot = robot
        self.bus = bus
        self.keys = signing.load_keys(bus.key_file)
        #: the inputs Zenoh caps per link for this peer, and at how many puts/s (0: none
        #: from us; a config file's own ``downsampling`` holds): flood_caps
        self.flood_capped = FLOOD_CAPPED.get(name, ())
        self.flood_cap_hz = flood_cap_hz(bus) if self.flood_capped else 0.0
        self.stop = threading.Event()
        self.drops: Counter[tuple[str, str]] = Counter()  # (topic, reason) -> count
        self.received: Counter[str] = Counter()
        #: extra figures for the exit report (a peer fills these in before closing)
        self.report: dict[str, Any] = {}
        self._session: zenoh.Session | None = None
        self._token: Any = None
        self._entities: list[Any] = []
        self._lock = threading.Lock()

    # -- life cycle ---------------------------------------------------------------------
    def open(self) -> Node:
        self._session = zenoh.open(zenoh_config(self.bus, self.robot, self.flood_capped))
        log.info(
            "%s: zenoh session %s open (listen %s, connect %s)",
            self.name,
            self._session.zid(),
            self.bus.listen,
            self.bus.connect,
        )
        return self

    def announce(self) -> None:
        """Declare this peer's liveliness token. Call it once the subscriptions are
        declared, so a peer waiting for this one knows it will hear it."""
        if self._token is None:
            self._token = self.session.liveliness().declare_token(
                messages.alive_key(self.robot, self.name)
            )

    def close(self) -> None:
        if self._session is None:
            return
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:  # already gone: closing must go on
                log.debug("undeclare failed", exc_info=True)
        self._entities.clear()
        if self._token is not None:
            try:
                self._token.undeclare()
            except Exception:
                log.debug("token undeclare failed", exc_info=True)
            self._token = None
        self._session.close()
        self._session = None
        if self.drops:
            log.warning("%s dropped: %s", self.name, self.drop_summary())
        # One parseable line, so a supervisor or a test reads the counters from the log.
        log.info("%s %s", EXIT_REPORT, json.dumps(self.exit_report(), sort_keys=True, default=str))

    def exit_report(self) -> dict[str, Any]:
        """node, robot, received (topic -> valid messages), drops ("topic:reason" ->
        count) and the peer's own :attr:`report` figures."""
        with self._lock:
            received = dict(self.received)
        return {
            "node": self.name,
            "robot": self.robot,
            "received": received,
            "drops": self.drop_summary(),
            "flood_cap_hz": self.flood_cap_hz,
            **self.report,
        }

    def __enter__(self) -> Node:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError(f"node {self.name} is not open")
        return self._session

    def install_signal_handlers(self) -> None:
        """SIGINT / SIGTERM set :attr:`stop` (the main loop then shuts down cleanly)."""

        def _handler(signum: int, _frame: Any) -> None:
            log.info("%s: signal %d, stopping", self.name, signum)
            self.stop.set()

        signal.signal(signal.SIGINT, _handler)
        signal.signal(signal.SIGTERM, _handler)

    def request_stop(self) -> None:
        self.stop.set()

    # -- pub / sub ----------------------------------------------------------------------
    def key(self, topic: str) -> str:
        return messages.key(self.robot, topic)

    def publisher(self, topic: str, *, block: bool = True) -> Publisher:
        """Declare a publisher on ``strata/<robot>/<topic>``. ``block`` (default): a
        full transmit queue waits instead of dropping (lockstep must lose nothing)."""
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        pub = self.session.declare_publisher(
            self.key(topic), congestion_control=cc, reliability=zenoh.Reliability.RELIABLE
        )
        self._entities.append(pub)
        return Publisher(pub, topic, self.keys)

    def subscribe(
        self,
        topic: str,
        handler: Handler,
        *,
        robot: str | None = None,
        max_age_s: float | None = None,
        trace: Any = None,
    ) -> None:
        """Call ``handler(msg, seq, stamp_ns)`` for every valid payload on ``topic``
        (``*`` allowed: one subscription, one callback thread, so the topics it covers
        arrive in the order they were published).

        First, the puts of this sample's sender that never came (Zenoh's flood cap on
        the link dropped them: :class:`SourceGaps`) are counted ``missed``. Then
        refused, counted in :attr:`drops` by reason, cheapest check first: a sample on
        any key but this robot's exact one (``wrong_key``: a put on ``strata/**`` or
        ``strata/*/wheels/command`` reaches a subscriber too), no or a malformed
        envelope, another message type's tag (``wrong_type``), a stamp older than
        ``max_age_s`` (``old_stamp``), a missing or bad signature where this peer
        verifies the topic (:mod:`controller.signing`), an undecodable payload or one
        failing its checks; also any exception in the handler. The subscriber keeps
        running. ``trace`` (a :class:`~controller.peers.ticktrace.TickTrace`): its
        ``<topic>.arrive`` mark of each sample, taken before any check.
        """
        robot = robot or self.robot
        tracing = trace is not None and trace.on
        wildcard = "*" in topic
        exact = messages.key(robot, topic)
        keys = self.keys
        gaps = SourceGaps()

        def _on_sample(sample: zenoh.Sample) -> None:
            t_in = time.monotonic_ns() if tracing else 0
            try:  # counting what never came must not cost what came
                missed = gaps.missed(sample)
            except Exception:
                missed = 0
            if missed:
                self.drop(topic, "missed", f"{missed} numbered puts never came", missed)
            try:
                key_expr = str(sample.key_expr)
                actual = topic
                if wildcard:  # one subscription for several topics keeps their order
                    parsed = messages.split_key(key_expr)
                    if parsed is None or parsed[0] != robot:
                        raise MessageError("wrong_key", key_expr)
                    actual = parsed[1]
                elif key_expr != exact:
                    raise MessageError("wrong_key", key_expr)
                att = sample.attachment
                env = messages.parse_envelope(None if att is None else att.to_bytes())
                seq, stamp = env.seq, env.stamp_ns
                if tracing:
                    trace.mark(seq, f"{actual}.arrive", t_in)
                want = messages.type_tag(messages.TOPICS[actual])
                if env.tag is not None and env.tag != want:
                    raise MessageError("wrong_type", f"{key_expr}: another message type's tag")
                if max_age_s is not None:
                    signing.check_stamp(stamp, time.time_ns(), max_age_s)
                payload = sample.payload.to_bytes()
                if keys.verifies(actual):
                    keys.verify(actual, key_expr, env, payload)
                elif actual in signing.MAY_SEND and env.tag is None:
                    # commands always come typed from a Strata publisher
                    raise MessageError("untyped", f"{key_expr}: no type tag")
                msg = messages.decode(actual, payload)
                if _has_unknown_fields(msg):
                    raise MessageError("wrong_schema", f"{actual}: fields its type does not have")
            except MessageError as exc:
                self.drop(topic, exc.reason, exc.detail)
                return
            except Exception as exc:  # nothing from the wire may crash a peer
                self.drop(topic, "undecodable", repr(exc))
                return
            with self._lock:
                self.received[topic] += 1
            try:
                handler(msg, seq, stamp)
            except MessageError as exc:
                self.drop(topic, exc.reason, exc.detail)
            except Exception:
                log.exception("%s: handler for %s failed; message dropped", self.name, topic)
                self.drop(topic, "handler_error", "")

        sub = self.session.declare_subscriber(messages.key(robot, topic), _on_sample)
        self._entities.append(sub)

    def subscribe_raw(self, key_expr: str, callback: Callable[[zenoh.Sample], None]) -> None:
        """A plain subscription (the recorder's ``strata/**``); errors are counted."""

        def _on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(sample)
            except Exception:
                log.exception("%s: raw handler failed", self.name)
                self.drop(str(sample.key_expr), "handler_error", "")

        sub = self.session.declare_subscriber(key_expr, _on_sample)
        self._entities.append(sub)

    def queryable(
        self,
        topic: str,
        callback: Callable[[zenoh.Query], None],
        *,
        max_age_s: float = 5.0,
    ) -> None:
        """Answer queries on ``strata/<robot>/<topic>``. A query on another key (a
        wildcard) or, where this peer verifies ``topic``, one without a valid signature
        of an allowed role no older than ``max_age_s``, is counted and answered with
        an error; a failing callback is logged and counted, the query goes unanswered
        (the caller times out)."""
        exact = self.key(topic)

        def _on_query(query: zenoh.Query) -> None:
            try:
                key_expr = str(query.key_expr)
                try:
                    if key_expr != exact:
                        raise MessageError("wrong_key", key_expr)
                    att = query.attachment
                    payload = query.payload.to_bytes() if query.payload is not None else b""
                    signing.verify_query(
                        self.keys,
                        topic,
                        key_expr,
                        None if att is None else att.to_bytes(),
                        payload,
                        time.time_ns(),
                        max_age_s,
                    )
                except MessageError as exc:
                    self.drop(topic, exc.reason, exc.detail)
                    query.reply(exact, json.dumps({"error": f"refused: {exc.reason}"}))
                    return
                callback(query)
            except Exception:
                log.exception("%s: query handler for %s failed", self.name, topic)
                self.drop(topic, "handler_error", "")

        q = self.session.declare_queryable(self.key(topic), _on_query)
        self._entities.append(q)

    def get(self, topic: str, payload: str | bytes = b"", timeout_s: float = 5.0) -> list[Any]:
        """Query ``strata/<robot>/<topic>`` (signed with this peer's key, if it has
        one); the replies that came within ``timeout_s``."""
        key_expr = self.key(topic)
        data = payload.encode() if isinstance(payload, str) else bytes(payload)
        att = None
        if self.keys.signer:
            att = self.keys.sign_query(key_expr, data, time.time_ns())
        return list(self.session.get(key_expr, payload=data, attachment=att, timeout=timeout_s))

    def ask(
        self, topic: str, timeout_s: float, payload: str | bytes = b""
    ) -> dict[str, Any] | None:
        """The first answer to a query on ``topic`` (:meth:`get`), decoded from JSON; the
        query is asked again each second until ``timeout_s``, since a link that is still
        coming up loses it. None: nobody answered."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            for reply in self.get(topic, payload, timeout_s=min(1.0, max(0.1, left))):
                ok = getattr(reply, "ok", None)
                if ok is not None:
                    answer: dict[str, Any] = json.loads(ok.payload.to_bytes())
                    return answer

    def drop(self, topic: str, reason: str, detail: str = "", count: int = 1) -> None:
        """Count ``count`` messages on ``topic`` dropped for ``reason`` (a short tag: it
        keys the exit report); ``detail`` goes to the log only. Peers call this for what
        they refuse themselves (a stale command, an unpaired frame), as the subscriber
        does for what it cannot decode."""
        with self._lock:
            before = self.drops[(topic, reason)]
            self.drops[(topic, reason)] = n = before + count
        if before == 0 or n // 1000 > before // 1000:  # once, then now and then
            log.warning(
                "%s: dropped a message on %s (%s: %s); %d so far",
                self.name,
                topic,
                reason,
                detail,
                n,
            )

    def drop_summary(self) -> dict[str, int]:
        with self._lock:
            return {f"{t}:{r}": n for (t, r), n in sorted(self.drops.items())}

    # -- liveliness ---------------------------------------------------------------------
    def alive_peers(self, timeout_s: float = 1.0) -> set[str]:
        """Names of the peers whose liveliness tokens are up for this robot."""
        names: set[str] = set()
        prefix = messages.alive_key(self.robot, "")
        for reply in self.session.liveliness().get(
            messages.alive_key(self.robot, "*"), timeout=timeout_s
        ):
            ok = getattr(reply, "ok", None)
            if ok is not None:
                names.add(str(ok.key_expr).removeprefix(prefix))
        return names

    def wait_for_peers(self, names: Iterable[str], timeout_s: float) -> set[str]:
        """Wait until every named peer is alive; returns those still missing."""
        want = set(names)
        deadline = time.monotonic() + timeout_s
        missing = want
        while not self.stop.is_set():
            missing = want - self.alive_peers(timeout_s=0.5)
            if not missing or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        return missing


def bus_from_args(
    listen: str | None,
    connect: str | None,
    config_file: str | None,
    key_file: str | None = None,
) -> BusOptions:
    """BusOptions from the comma-separated CLI flags (env STRATA_CONNECT and
    STRATA_KEY_FILE as fallbacks)."""

    def _split(s: str | None) -> list[str]:
        return [e.strip() for e in (s or "").split(",") if e.strip()]

    return BusOptions(
        _split(listen),
        _split(connect or os.environ.get("STRATA_CONNECT")),
        config_file or "",
        key_file or os.environ.get("STRATA_KEY_FILE", ""),
    )
