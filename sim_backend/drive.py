"""Simulated wheel drive: the HAL base class's behaviour on the sim world's motors."""

from __future__ import annotations

import time
from collections.abc import Callable

from hal.drive import DriveConfig, WheelDrive, WheelSample
from sim_backend.world import SimWorld


class SimDrive(WheelDrive):
    """Torque drive of a :class:`SimWorld` robot.

    Clamping, NaN rejection, the command timeout (idle or hold), health and re-arm are
    the base class's; the hooks only pass torques to the world and read the wheels.
    Idle (``_engage(False)``) means zero torque and free wheels, as an ODrive in IDLE.
    ``clock`` (seconds) measures command age; the sim hardware passes simulated time.
    """

    def __init__(
        self,
        world: SimWorld,
        config: DriveConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(config, clock)
        self.world = world

    def _connect(self) -> None:
        self.world.connect()
        self.world.set_wheels_engaged(False)

    def _close(self) -> None:
        """The world stays up: it belongs to the hardware bundle."""

    def _apply(self, left_nm: float, right_nm: float) -> None:
        self.world.set_wheel_torques(left_nm, right_nm)

    def _read_state(self) -> tuple[WheelSample, WheelSample]:
        return self.world.wheel_states()

    def _engage(self, on: bool) -> None:
        self.world.set_wheels_engaged(on)
