"""Robot time from ticks: hostile sequence numbers and clocks do not move the axis."""

from __future__ import annotations

from controller.mcaplog.timebase import MAX_TICK_SKEW, RobotClock

P = 33_333_333  # ns, one 30 Hz period


def test_a_ticked_message_gets_its_ticks_time_and_others_the_latest() -> None:
    c = RobotClock(P)
    c.on_clock(10, 10 * P)
    assert c.of("camera/wide/image", 11) == 11 * P
    assert c.of("learner/events", 123456) == 11 * P  # not ticked: the latest so far
    assert c.of(None, 5) == 11 * P  # another robot's message


def test_hostile_sequence_numbers_and_clocks_keep_the_axis() -> None:
    c = RobotClock(P)
    c.on_clock(10, 10 * P)
    assert c.of("clock", 10) == 10 * P
    assert c.of("wheels/command", 2**40) == 10 * P  # far from the clock: the latest
    assert c.of("wheels/command", 10 + MAX_TICK_SKEW + 1) == 10 * P
    c.on_clock(2**40, 2**62)  # a clock whose time is not its tick's
    c.on_clock(11, 10**18)
    assert c.of("clock", 12) == 12 * P  # still anchored on tick 10
    assert c.refused == 4
    assert c.latest == 12 * P
