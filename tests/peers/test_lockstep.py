"""The hal's command gates, in process: the lockstep slot of a simulated hal and the
wall-clock gate of a real one (which applies commands on arrival), driven with the
ticks a frozen-then-resumed, replaying or duplicating controller would send."""

from __future__ import annotations

import threading
import time

from controller.peers.lockstep import LockstepGate, WallClockGate


def test_in_order_commands_pass_a_backlog_after_a_freeze_does_not() -> None:
    gate = WallClockGate(max_age_ticks=6)  # 0.2 s command timeout at 30 Hz
    assert [gate.admit(k, k) for k in range(10)] == [None] * 10
    # frozen at tick 10 for 1 s (30 ticks), then it answers its queued goals 10..40 at once
    verdicts = [gate.admit(k, 40) for k in range(10, 41)]
    assert verdicts[:24] == ["stale"] * 24  # older than the command timeout: never applied
    assert verdicts[24:] == [None] * 7  # ticks 34..40, each newer than the last applied


def test_duplicates_replays_and_future_ticks_are_dropped() -> None:
    gate = WallClockGate(max_age_ticks=6)
    assert gate.admit(100, 100) is None
    assert gate.admit(100, 101) == "duplicate"
    assert gate.admit(99, 101) == "stale"  # out of order: older than the last applied
    assert gate.admit(2**64 - 1, 101) == "future"
    assert gate.admit(102, 101) == "future"
    assert gate.admit(101, 101) is None  # the future ones did not move the gate
    assert gate.admit(5, 101) == "stale"


def test_lockstep_takes_the_first_command_of_the_open_tick_only() -> None:
    gate = LockstepGate()
    gate.begin(7)
    assert gate.offer(6, "old") == ("stale", "tick 6 < 7")
    assert gate.offer(8, "early") == ("future", "tick 8 > 7")
    assert gate.offer(7, "first") is None
    assert gate.offer(7, "second") == ("duplicate", "tick 7")
    assert gate.wait(1.0, threading.Event()) == "first"  # already there: no wait
    gate.begin(8)  # the next tick starts empty: a command for 7 is now stale
    assert gate.offer(7, "late") == ("stale", "tick 7 < 8")
    assert gate.command is None


def test_lockstep_wait_returns_when_the_command_comes_or_after_the_timeout() -> None:
    gate, stop = LockstepGate(), threading.Event()
    gate.begin(3)
    t0 = time.monotonic()
    assert gate.wait(0.2, stop) is None  # nobody answered tick 3
    assert 0.15 <= time.monotonic() - t0 < 2.0
    gate.begin(4)
    threading.Timer(0.05, gate.offer, args=(4, "cmd4")).start()
    t0 = time.monotonic()
    assert gate.wait(5.0, stop) == "cmd4"  # woken by the command, long before 5 s
    assert time.monotonic() - t0 < 2.0


def test_once_per_tick_acts_once_and_takes_a_restart() -> None:
    from controller.peers.lockstep import OncePerTick

    now = [0.0]
    once = OncePerTick(reset_after_s=2.0, clock=lambda: now[0])
    assert once.admit(5) is None
    assert [once.admit(5) for _ in range(1000)] == ["duplicate"] * 1000  # a flood: counted
    assert once.admit(3) == "stale"
    assert once.admit(6) is None
    now[0] = 2.5  # nothing admitted for 2.5 s: a restarted hal counting from 0 is taken
    assert once.admit(0) is None
    assert once.admit(1) is None
