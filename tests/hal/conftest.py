"""Shared fixtures: a fresh virtual CAN channel per test, the emulated ODrive on it, a
sniffer bus that records every frame with its arrival time."""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Iterator

import can
import pytest

from hal.can.drive import CanDriveConfig, CanWheelDrive
from hal.can.emulator import EmulatedODrive
from hal.drive import DriveConfig
from tests.util import wait_until

_counter = itertools.count()


class Sniffer:
    """Another node on the virtual bus: records (monotonic arrival time, message)."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.frames: list[tuple[float, can.Message]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.bus.recv(timeout=0.02)
            if m is not None:
                with self._lock:
                    self.frames.append((time.monotonic(), m))

    def sent_by_host(self, cmd: int | None = None) -> list[tuple[float, can.Message]]:
        """Frames of host -> ODrive commands (not heartbeats / encoder estimates)."""
        with self._lock:
            out = [(t, m) for t, m in self.frames if (m.arbitration_id & 0x1F) not in (0x01, 0x09)]
        return [(t, m) for t, m in out if cmd is None or (m.arbitration_id & 0x1F) == cmd]

    def close(self) -> None:
        self._stop.set()
        self._t.join(1.0)
        self.bus.shutdown()


@pytest.fixture
def channel() -> str:
    return f"strata-test-{next(_counter)}-{time.monotonic_ns()}"


@pytest.fixture
def sniffer(channel: str) -> Iterator[Sniffer]:
    s = Sniffer(channel)
    yield s
    s.close()


@pytest.fixture
def emulator(channel: str) -> Iterator[EmulatedODrive]:
    with EmulatedODrive(channel, (0, 1), heartbeat_period_s=0.05, encoder_period_s=0.01) as emu:
        yield emu


def make_drive(channel: str, **drive_kw: float | str) -> CanWheelDrive:
    cc = CanDriveConfig(
        interface="virtual", channel=channel, heartbeat_period_s=0.05, startup_timeout_s=1.0
    )
    return CanWheelDrive(cc, DriveConfig(**drive_kw))  # type: ignore[arg-type]


def wait_for(cond, timeout: float = 1.0) -> bool:
    """:func:`tests.util.wait_until` at the CAN tests' pace (1 s, 5 ms polls)."""
    return wait_until(cond, timeout, poll_s=0.005)
