"""The wall-clock hal's command gate (a real robot applies commands on arrival).

Unit level: the CAN backend that runs the hal on the wall clock is not on this
branch, so the gate is exercised directly with the ticks a frozen-then-resumed,
replaying or duplicating controller would send."""

from __future__ import annotations

from controller.peers.hal_peer import WallClockGate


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
