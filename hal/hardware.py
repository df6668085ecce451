"""A robot's hardware as a hal peer sees it: named cameras, one wheel drive, a clock.

The simulator and a real robot both present this. ``advance()`` moves time on by one
control period: the simulator steps its physics (lockstep: time moves only when the
peer says so), a real robot sleeps until the next period starts.

A simulator also offers :class:`SimControls` (put the robot and the ball somewhere,
start over, read the true poses); callers ask ``isinstance(hw, SimControls)``.
"""

from __future__ import annotations

import abc
import time
from typing import Any, Protocol, runtime_checkable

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


@runtime_checkable
class SimControls(Protocol):
    """What only a simulator can do: place the robot and the ball, go back to the
    world's initial state, and tell the true poses. Positions in metres in the world
    frame (x towards the goal, y to the left, origin at the field's centre), yaw in
    radians counter-clockwise from world x.

    A structural check: ``isinstance(hw, SimControls)`` holds for any object with these
    methods (``sim_backend.hardware.SimHardware`` is one; a real robot is not).
    """

    def place_robot(self, x: float, y: float, yaw: float) -> None:
        """Put the robot at rest at (x, y), heading ``yaw``."""

    def place_ball(self, x: float, y: float) -> None:
        """Put the ball at rest at (x, y)."""

    def restore_start(self) -> None:
        """Put robot, ball and wheels back as they were right after ``connect()``,
        torques off; time keeps running."""

    def ground_truth(self, vision: bool = False) -> dict[str, Any]:
        """Poses of robot, ball and goal; with ``vision`` also what each camera sees."""
