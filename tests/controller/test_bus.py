"""Two real Zenoh peers on loopback: stamped puts arrive, malformed ones are counted
and dropped, and the subscriber keeps working."""

from __future__ import annotations

import time

from controller import messages as m
from controller.bus import Node
from tests.controller.conftest import wait_until


def test_put_carries_seq_and_stamp(node_pair: tuple[Node, Node]) -> None:
    a, b = node_pair
    got: list[tuple[int, int, float]] = []
    a.subscribe("wheels/command", lambda msg, seq, stamp: got.append((seq, stamp, msg.left)))
    pub = b.publisher("wheels/command")
    assert wait_until(lambda: pub.matched)
    t = time.time_ns()
    for i in range(5):
        pub.put(m.WheelCommand(tick=i, left=0.1 * i))
    assert wait_until(lambda: len(got) == 5)
    assert [g[0] for g in got] == [0, 1, 2, 3, 4]
    assert all(g[1] >= t for g in got)
    assert got[3][2] == 0.1 * 3


def test_malformed_payloads_are_counted_and_dropped(node_pair: tuple[Node, Node]) -> None:
    a, b = node_pair
    good: list[float] = []
    a.subscribe("wheels/command", lambda msg, seq, stamp: good.append(msg.left))
    key = a.key("wheels/command")
    pub = b.publisher("wheels/command")
    assert wait_until(lambda: pub.matched)
    s = b.session
    tag = m.type_tag(m.WheelCommand)
    s.put(key, b"\xff\xff\xff", attachment=m.pack_envelope(0, 0, tag))  # undecodable
    s.put(key, m.encode(m.WheelCommand(left=0.5)))  # no envelope
    s.put(key, m.encode(m.WheelCommand(left=0.5)), attachment=b"123")  # bad envelope
    s.put(key, m.encode(m.WheelCommand(left=float("nan"))), attachment=m.pack_envelope(1, 0, tag))
    s.put(key, m.encode(m.WheelCommand(left=0.5)), attachment=m.pack_envelope(1, 0))  # untyped
    pub.put(m.WheelCommand(tick=9, left=0.25))  # and a good one still gets through
    assert wait_until(lambda: good == [0.25] and sum(a.drops.values()) == 5)
    assert a.drops == {
        ("wheels/command", "undecodable"): 1,
        ("wheels/command", "no_envelope"): 1,
        ("wheels/command", "bad_envelope"): 1,
        ("wheels/command", "non_finite"): 1,
        ("wheels/command", "untyped"): 1,
    }


def test_handler_exception_is_counted_not_fatal(node_pair: tuple[Node, Node]) -> None:
    a, b = node_pair
    calls: list[int] = []

    def handler(msg, seq, stamp):
        calls.append(seq)
        if seq == 0:
            raise RuntimeError("boom")

    a.subscribe("clock", handler)
    pub = b.publisher("clock")
    assert wait_until(lambda: pub.matched)
    pub.put(m.Clock(tick=0))
    pub.put(m.Clock(tick=1))
    assert wait_until(lambda: calls == [0, 1])
    assert a.drops[("clock", "handler_error")] == 1


def test_liveliness_shows_announced_peers(node_pair: tuple[Node, Node]) -> None:
    a, b = node_pair
    b.announce()
    assert wait_until(lambda: "test-b" in a.alive_peers(timeout_s=0.5), 5.0)
    assert a.wait_for_peers(["test-b"], 2.0) == set()
    assert a.wait_for_peers(["nobody"], 0.3) == {"nobody"}


def test_free_ports_lie_below_the_ephemeral_range_and_are_never_handed_out_twice() -> None:
    import socket

    from controller import bus as busmod

    lo, _ = busmod._ephemeral_range()
    ports = [busmod.free_port() for _ in range(40)]
    assert len(set(ports)) == 40
    assert all(20000 <= p < lo for p in ports)  # no outgoing connection's source port
    with socket.socket() as s:  # and each was bindable when handed out: this one still is
        s.bind(("127.0.0.1", ports[-1]))
