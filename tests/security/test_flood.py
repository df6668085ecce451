"""A flood from one peer on the default bus: counted, and the lockstep goes on.

Real peers (``strata node`` hal, vision and explorer on loopback, a PyBullet world)
and a real flooding Zenoh session in the test. Zenoh's per-link cap (opt-in, turned on here,
controller/bus.py ``flood_caps``) drops most of a flood in Rust; the hal counts those
from the flooder's sample numbers (``missed``) and what reaches Python by reason, so
every put of a numbered flood is accounted for, exactly. Not timed: the assertions
are on counts and on progress, not on rates (bench/flood.py measures those).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import zenoh

from controller import messages as m
from controller.bus import (
    DEFAULT_FLOOD_CAP_HZ,
    BusOptions,
    Node,
    SourceGaps,
    free_port,
    loopback_endpoint,
    zenoh_config,
)
from controller.config import load_config
from tests.faults.stack import FaultStack
from tests.util import wait_until

TICKS = 400
FLOOD = 20_000


def _flooder(connect: list[str], key: str) -> tuple[zenoh.Session, zenoh.Publisher]:
    s = zenoh.open(zenoh_config(BusOptions([], connect, "")))
    # BLOCK: the flooder itself drops nothing, so every put missing is Zenoh's cap
    pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    assert wait_until(lambda: bool(pub.matching_status.matching), 20.0)
    return s, pub


def _burst(pub: zenoh.Publisher, payload: bytes, att: bytes, n: int, numbered: bool) -> int:
    """One put, a pause, ``n`` puts back to back, a pause and one more. The cap lets
    the first and the last through, so the hal knows where the numbers start (the
    gap before the first number it sees cannot be counted: once the first put of the
    burst itself was cut, 40 puts went uncounted) and the gap before the last is
    counted too. Returns the puts made."""
    for i in range(n + 2):
        if i in (1, n + 1):
            time.sleep(0.05)  # >> 1 / the cap
        info = zenoh.SourceInfo(pub.id, i) if numbered else None
        pub.put(payload, attachment=att, source_info=info)
    return n + 2


def _sum(drops: dict[str, int], topic: str) -> int:
    return sum(v for k, v in drops.items() if k.rpartition(":")[0] == topic)


@pytest.fixture(autouse=True)
def _cap_on(monkeypatch: pytest.MonkeyPatch) -> None:
    """The cap is opt-in: these tests turn it on at the suggested rate (the peers they
    start inherit the environment)."""
    monkeypatch.setenv("STRATA_FLOOD_CAP_HZ", str(DEFAULT_FLOOD_CAP_HZ))


def test_the_cap_is_off_unless_asked_for(monkeypatch: pytest.MonkeyPatch) -> None:
    from controller.bus import BusOptions, flood_cap_hz

    monkeypatch.delenv("STRATA_FLOOD_CAP_HZ")
    assert flood_cap_hz(BusOptions([], [], "")) == 0.0


def test_a_flood_into_the_hal_and_the_explorer_is_counted_and_the_lockstep_goes_on(
    tmp_path: Path,
) -> None:
    cfg = load_config(seed=0)
    # Not timed: a load stall (another session's) must not pass for a lost command, so
    # the hal waits long for each (a lost one still shows in ticks_without_command).
    cfg.hal.lockstep_timeout_s = 5.0
    st = FaultStack(tmp_path, TICKS, record=False, cfg=cfg).start()
    try:
        st.wait_tick(30)
        # 1. stale commands into the hal, numbered (as a Strata publisher numbers them)
        s, pub = _flooder(st.buses["hal"].listen, m.key(st.robot, "wheels/command"))
        try:
            stale = m.encode(m.WheelCommand(tick=0, left=1.0, right=1.0, source="flood"))
            att = m.pack_envelope(0, time.time_ns(), m.type_tag(m.WheelCommand))
            k0 = st.probe.last_tick
            puts = _burst(pub, stale, att, FLOOD, numbered=True)
            # 2. the same, anonymous: Zenoh's drops go uncounted, what reaches Python is
            anon = _burst(pub, stale, att, FLOOD // 4, numbered=False)
        finally:
            s.close()
        # 3. current-tick goals into the explorer, numbered
        s, gpub = _flooder(st.buses["explorer"].listen, m.key(st.robot, "vision/goal"))
        try:
            tick = st.probe.last_tick
            goal = m.encode(m.VisionGoal(tick=tick))
            gatt = m.pack_envelope(tick, time.time_ns(), m.type_tag(m.VisionGoal))
            gputs = _burst(gpub, goal, gatt, FLOOD, numbered=True)
        finally:
            s.close()
        assert st.probe.last_tick > k0, "no tick during or after the flood"
        codes = st.finish(timeout_s=120)
    finally:
        st.kill_all()
        st.probe.close()
    assert codes["hal"] == 0, st.peers["hal"].tail()
    hal, explorer = st.report("hal"), st.report("explorer")
    assert hal["flood_cap_hz"] == DEFAULT_FLOOD_CAP_HZ
    # The lockstep lost nothing: every tick got its command, from the explorer.
    assert hal["ticks"] == TICKS, hal
    assert hal["ticks_without_command"] == 0, hal
    assert hal["commands_applied"] == TICKS, hal
    drops = hal["drops"]
    # Zenoh's cap dropped most of it in Rust, and each of those is counted ...
    assert drops["wheels/command:missed"] > FLOOD // 2, drops
    # ... and every other put of the numbered flood reached Python and was refused,
    # counted by reason (stale: tick 0; old_stamp once its stamp aged): all accounted
    # for, exactly. The anonymous flood adds what got past the cap, at least its last put.
    counted = _sum(drops, "wheels/command")
    assert puts + 1 <= counted <= puts + anon, (counted, puts, anon, drops)
    assert counted - drops["wheels/command:missed"] < puts, drops  # mostly cut in Rust
    # The explorer answered once per tick: the flood's goals are missed or counted.
    edrops = explorer["drops"]
    assert edrops["vision/goal:missed"] > FLOOD // 2, edrops
    assert explorer["commands"] <= TICKS + 1, explorer
    # every goal of the flood is accounted for: missed, refused, or (at most one,
    # its tick's first) answered in place of vision's, which then counts duplicate
    assert _sum(edrops, "vision/goal") >= gputs - 1, (gputs, edrops)


def test_source_gaps_count_what_a_numbered_sender_never_delivered() -> None:
    """Two real sessions on loopback, the receiver's Node capped: a numbered burst is
    counted to the put (``missed`` + received == puts), an unnumbered one is not."""
    port = free_port()
    rx = Node("explorer", "r0", BusOptions([loopback_endpoint(port)], [], ""))  # capped
    got: list[int] = []
    with rx:
        rx.subscribe("vision/goal", lambda msg, seq, stamp: got.append(seq))
        tx = Node("tx", "r0", BusOptions([], [loopback_endpoint(port)], ""))
        with tx:
            pub = tx.publisher("vision/goal")
            assert wait_until(lambda: pub.matched, 20.0)
            for i in range(2000):  # a Strata publisher numbers every put itself
                pub.put(m.VisionGoal(tick=i))
            time.sleep(0.05)
            pub.put(m.VisionGoal(tick=2000))
            assert wait_until(lambda: 2000 in got, 20.0)
        missed = rx.drop_summary().get("vision/goal:missed", 0)
        assert missed > 0, "the cap let a back-to-back burst through"
        assert missed + len(got) == 2001, (missed, len(got))
        assert json.loads(json.dumps(rx.exit_report()))["flood_cap_hz"] == DEFAULT_FLOOD_CAP_HZ


def test_source_gaps_ignore_duplicates_and_bound_made_up_numbers() -> None:
    class S:  # what SourceGaps reads of a zenoh.Sample
        def __init__(self, src: str, sn: int) -> None:
            self.source_info = type("I", (), {"source_id": src, "source_sn": sn})()

    g = SourceGaps()
    assert [g.missed(S("a", n)) for n in (5, 6, 6, 4, 9)] == [0, 0, 0, 0, 2]
    assert g.missed(S("a", 2**64 - 1)) == SourceGaps.MAX_GAP
    assert g.missed(type("N", (), {"source_info": None})()) == 0
    for i in range(SourceGaps.MAX_SOURCES + 10):  # made-up ids cost no memory
        g.missed(S(f"id{i}", 1))
    assert len(g._last) == SourceGaps.MAX_SOURCES
