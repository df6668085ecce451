"""Frame pairing in process: frames in, each tick's pair out, what was given up counted."""

from __future__ import annotations

from typing import Any

from controller.vision.pairing import FramePairer

CAMS = ("wide", "omni")


class Clock:
    """A clock the test moves by hand (s)."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_a_tick_pairs_once_both_cameras_frames_are_in() -> None:
    p = FramePairer(CAMS)
    assert p.add("wide", 5, "w5") is None
    assert p.pending == 1
    assert p.add("omni", 5, "o5") == {"wide": "w5", "omni": "o5"}
    assert (p.pending, p.paired) == (0, 1)
    assert p.add("omni", 6, "o6") is None  # either camera may come first
    assert p.add("wide", 6, "w6") == {"omni": "o6", "wide": "w6"}
    assert not p.drops


def test_a_second_frame_of_a_camera_is_a_duplicate_and_the_first_is_kept() -> None:
    seen: list[tuple[str, str, str]] = []
    p = FramePairer(CAMS, on_drop=lambda *a: seen.append(a))
    p.add("wide", 9, "first")
    assert p.add("wide", 9, "again") is None
    assert p.drops == {("camera/wide/image", "duplicate"): 1}
    assert seen == [("camera/wide/image", "duplicate", "seq 9")]
    assert p.add("omni", 9, "o") == {"wide": "first", "omni": "o"}


def test_a_tick_that_waited_too_long_is_given_up() -> None:
    clock = Clock()
    p = FramePairer(CAMS, wait_s=1.0, clock=clock)
    p.add("wide", 1, "w1")  # its omni frame never comes
    clock.t += 1.5
    p.add("wide", 2, "w2")  # the next incomplete tick: the stale one goes
    assert p.drops == {("camera/*/image", "unpaired"): 1}
    assert p.pending == 1
    assert p.add("omni", 1, "o1") is None  # too late: it starts a new incomplete tick
    assert p.add("omni", 2, "o2") == {"wide": "w2", "omni": "o2"}


def test_hostile_sequence_numbers_do_not_push_out_the_real_tick() -> None:
    p = FramePairer(CAMS, max_pending=30, clock=Clock())
    assert p.add("wide", 999, "w") is None
    assert p.add("omni", 999, "o") is not None  # a tick has paired: 999 is the reference
    frames: list[Any] = []
    for k in range(1000, 1020):
        p.add("wide", k, f"w{k}")
        p.add("omni", 2**63 + k, "far future")
        p.add("wide", k - 500, "far past")
        for j in range(40):  # a flood of distinct ticks
            p.add("wide", 10**12 + 1000 * k + j, "flood")
        frames.append(p.add("omni", k, f"o{k}"))
    assert frames == [{"wide": f"w{k}", "omni": f"o{k}"} for k in range(1000, 1020)]
    assert p.pending <= 30 and p.pending_max <= 31  # bounded, whatever arrives
    assert p.drops[("camera/*/image", "unpaired")] == 20 * 42 - p.pending


def test_before_any_pair_the_oldest_arrival_goes_first() -> None:
    p = FramePairer(CAMS, max_pending=3, clock=Clock())
    for k in range(4):
        p.add("wide", k, k)
    assert p.pending == 3
    assert p.add("omni", 0, "o") is None  # tick 0 was the one given up
    assert p.add("omni", 3, "o") == {"wide": 3, "omni": "o"}
