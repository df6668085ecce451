"""A robot's hardware as a hal peer sees it: named cameras, one wheel drive, a clock.

The simulator and a real robot both present this. ``advance()`` moves time on by one
control period: the simulator steps its physics (lockstep: time moves only when the
peer says so), a real robot sleeps until the next period starts.
"""

from __future__ import annotations

import abc
import time
from typing import Any

from hal.camera import Camera
from hal.drive import WheelDrive


class Hardware(abc.ABC):
    """Cameras + drive + control clock. Subclasses fill ``cameras`` and ``drive``."""

    #: True when time advances only through :meth:`advance` (a simulator).
    lockstep: bool = False

    def __init__(self, period_s: float) -> None:
        self.period_s = float(period_s)
        self.cameras: dict[str, Camera] = {}
        self.drive: WheelDrive | None = None
        self.tick = 0
        self._next: float | None = None  # monotonic start of the next period (wall clock)

    def connect(self) -> None:
        for cam in self.cameras.values():
            cam.connect()
        if self.drive is not None:
            self.drive.connect()

    def close(self) -> None:
        errors: list[BaseException] = []
        if self.drive is not None:
            try:
                self.drive.close()
            except Exception as exc:  # close the cameras even if the drive fails
                errors.append(exc)
        for cam in self.cameras.values():
            try:
                cam.close()
            except Exception as exc:
                errors.append(exc)
        if errors:
            raise errors[0]

    def __enter__(self) -> Hardware:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def advance(self) -> None:
        """Move time on by one period. Default: sleep to the next period boundary."""
        self._next = (time.monotonic() if self._next is None else self._next) + self.period_s
        delay = self._next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:  # late: do not try to catch up with a burst
            self._next = time.monotonic()
        self.tick += 1

    @property
    def sim_time_ns(self) -> int:
        """Time since start in ns, counted in control periods."""
        return round(self.tick * self.period_s * 1e9)

    def ground_truth(self) -> dict[str, Any] | None:
        """Poses of robot, ball and goal (simulator only; None on a real robot).
        For analysis and tests, never for the controller."""
        return None
