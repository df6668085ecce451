"""Simulated wheel drive: the HAL base class's behaviour on the sim world's motors."""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from typing import Any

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

    #: the base class's state a command, a timeout, a fault or a rearm changes
    #: (tests/sim_backend/test_snapshot.py checks that nothing else changes)
    STATE = ("_health", "_fault", "_engaged", "_last_command", "_applied", "_stats")

    def save_state(self) -> dict[str, Any]:
        """The drive's state now (not the world's: :meth:`SimWorld.save_state`)."""
        with self._lock:
            return {a: copy.copy(getattr(self, a)) for a in self.STATE}

    def restore_state(self, state: dict[str, Any]) -> None:
        """Back to ``state`` (:meth:`save_state`)."""
        with self._lock:
            for a, v in state.items():
                setattr(self, a, copy.copy(v))
