"""The speculating hal loop gives the same bits as the plain one (``[hal] speculate``).

The hal's own tick loop (controller.peers.hal_io.run_ticks) on the real PyBullet
world, twice, with and without speculation, with the same script: commands held and
changed, ticks without a command (the timeout action), a command the drive refuses
(not finite), a ``strata stop`` and a ``strata rearm`` arriving while the hal waits
for a command (with speculation: while a guess is out), and a ``sim/place`` between
ticks. Everything the hal publishes (images, wheel state, pose, clock) must be equal,
tick by tick, apart from wall-clock stamps.
"""

from __future__ import annotations

import json
import math
import threading
from types import SimpleNamespace
from typing import Any

from controller import messages
from controller.config import load_config
from controller.peers.hal_io import GuardedDrive, PlaceQueue, TickPublisher, run_ticks
from controller.peers.lockstep import LockstepGate
from controller.peers.speculation import Speculator
from sim_backend.hardware import SimHardware

TICKS = 160


class _Pub:
    def __init__(self, sink: list, topic: str) -> None:
        self.sink, self.topic = sink, topic

    def put(self, msg: Any, *, seq: int, stamp_ns: int) -> None:
        self.sink.append((self.topic, seq, msg))


class _Node:
    """What TickPublisher and GuardedDrive use of a Node, recording every put."""

    def __init__(self) -> None:
        self.puts: list[tuple[str, int, Any]] = []
        self.drops: list[tuple[str, str]] = []

    def publisher(self, topic: str) -> _Pub:
        return _Pub(self.puts, topic)

    def drop(self, topic: str, reason: str, detail: str = "") -> None:
        self.drops.append((topic, reason))


class _Query:
    def __init__(self, payload: dict | None = None) -> None:
        self.key_expr = "strata/r0/test"
        self.payload = (
            None
            if payload is None
            else SimpleNamespace(to_bytes=lambda: json.dumps(payload).encode())
        )
        self.replies: list[str] = []

    def reply(self, _key: str, text: str) -> None:
        self.replies.append(text)


def _command(k: int) -> Any:
    """The controller's answer to tick k: None (no answer), else a WheelCommand."""
    if k % 31 == 30:
        return None
    if k == 57:
        left = math.nan  # refused by the drive, counted
    else:
        left = [0.5, -0.3, 0.8, 0.2][(k // 23) % 4]
    return messages.WheelCommand(tick=k, left=left, right=0.4 if (k // 37) % 2 else -0.1)


class _Script(LockstepGate):
    """The slot, answered as the controller would, with the operator's acts while the
    hal waits for tick k's command."""

    def __init__(self, drive: GuardedDrive, places: PlaceQueue) -> None:
        super().__init__()
        self.drive, self.places = drive, places

    def begin(self, tick: int) -> None:
        super().begin(tick)
        if tick % 3 == 0:  # a quick controller: in before the hal guesses (undone early)
            self.answer(tick)

    def answer(self, k: int) -> None:
        if self.command is None and (c := _command(k)) is not None:
            self.offer(k, c)

    def wait(self, timeout_s: float, stop: threading.Event) -> Any:
        k = self.tick
        self.answer(k)
        if k == 40:
            self.drive.on_stop(_Query(), k)
        if k == 46:
            self.drive.on_rearm(_Query())
        if k == 70:
            self.places.on_query(_Query({"x": 0.5, "y": -0.5, "yaw": 1.0, "ball": [1.0, 0.0]}))
        return super().wait(timeout_s, stop)


def _run(speculate: bool) -> tuple[list, list, Any]:
    hw = SimHardware(load_config(seed=0), seed=0)
    node = _Node()
    with hw:
        drive = GuardedDrive(node, hw.drive)  # type: ignore[arg-type]
        out = TickPublisher(node, hw, drive.limit, threaded=speculate)  # type: ignore[arg-type]
        places = PlaceQueue(hw)
        slot = _Script(drive, places)
        spec = Speculator(hw, drive) if speculate else None
        run_ticks(hw, drive, slot, out, places, TICKS, 0.01, threading.Event(), spec)
        out.close()
        if spec is not None:
            spec.close()
    return node.puts, node.drops, spec


def _comparable(topic: str, msg: Any) -> Any:
    if topic.startswith("camera/"):
        return msg.width, msg.height, msg.data
    m = type(msg)()
    m.CopyFrom(msg)
    if hasattr(m, "stamp_ns"):
        m.stamp_ns = 0
    return m.SerializeToString()


def test_speculation_publishes_the_same_as_without() -> None:
    plain, plain_drops, _ = _run(False)
    spec, spec_drops, s = _run(True)
    # every path, several times: kept, undone after the wait, undone early
    assert s.hits > 40 and s.misses >= 5 and s.aborted >= 2 and s.replayed > 0, vars(s)
    assert len(spec) == len(plain) == TICKS * 5
    for (t1, k1, m1), (t2, k2, m2) in zip(plain, spec, strict=True):
        assert (t1, k1) == (t2, k2)
        assert _comparable(t1, m1) == _comparable(t2, m2), f"{t1} of tick {k1} differs"
    # refused: the NaN command and the commands of ticks 41..45 (stopped until the rearm)
    assert plain_drops == spec_drops
    assert len(plain_drops) >= 6 and set(plain_drops) == {("wheels/command", "drive_refused")}


def test_only_a_checkpointable_lockstep_hal_speculates() -> None:
    from controller.peers.speculation import can_speculate
    from tests.fakes import FakeSim

    assert can_speculate(SimHardware(load_config(seed=0), seed=0))
    # lockstep, but nothing to go back with (as a CAN bus to the emulated ODrive)
    assert not can_speculate(FakeSim())
