"""The simulated robot as a :class:`hal.hardware.Hardware` bundle (lockstep) with the
simulator's controls (:class:`hal.hardware.SimControls`)."""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING, Any

from hal.hardware import Hardware, SimControls
from sim_backend.camera import make_sim_cameras
from sim_backend.config import SimRunConfig
from sim_backend.drive import SimDrive
from sim_backend.world import SimWorld, load_world

__all__ = ["SimHardware", "make_sim_cameras"]

log = logging.getLogger(__name__)


class SimHardware(Hardware):
    """Both sim cameras and the sim drive on one :class:`SimWorld`.

    ``config`` is the whole merged Strata config (``controller.config.load_config()``):
    ``hal.period_s``, ``hal.drive`` and ``sim.world`` are read. Lockstep: time moves
    only by :meth:`advance`, one control period of physics per call.

    The drive's command timeout is measured in simulated time and checked once per
    :meth:`advance` (its watchdog thread is off), so a run is the same however fast
    the host is: a command older than ``command_timeout_s`` of sim time stops the
    wheels at the next tick, idling or holding as ``timeout_action`` says.
    """

    lockstep = True

    def __init__(self, config: SimRunConfig, seed: int) -> None:
        super().__init__(config.hal.period_s)  # checked > 0 by the config's coercer
        drive_cfg = dataclasses.replace(config.hal.drive, watchdog_period_s=0.0)
        self.world = SimWorld(load_world(config.sim.world or None), seed)
        self.cameras = make_sim_cameras(self.world)
        self.drive: SimDrive = SimDrive(self.world, drive_cfg, clock=lambda: self.world.sim_time_s)

    def connect(self) -> None:
        self.world.connect()
        super().connect()

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.world.close()

    def advance(self) -> None:
        """Check the command timeout, then step the world by one control period."""
        self.step_world()
        self.tick += 1

    def step_world(self) -> None:
        """:meth:`advance` without counting the tick (a speculative step: the hal
        counts it once the tick's command confirmed it)."""
        self.drive.poll()
        self.world.step(self.period_s)

    def save_state(self) -> Any:
        """Everything a tick changes: world, drive, the cameras' frame counters and the
        tick; :meth:`restore_state` goes back to it, :meth:`discard_state` frees it."""
        cams = {name: cam._seq for name, cam in self.cameras.items()}
        return self.world.save_state(), self.drive.save_state(), cams, self.tick

    def restore_state(self, state: Any) -> None:
        world, drive, cams, tick = state
        self.world.restore_state(world)
        self.drive.restore_state(drive)
        for name, seq in cams.items():
            self.cameras[name]._seq = seq
        self.tick = tick

    def discard_state(self, state: Any) -> None:
        self.world.discard_state(state[0])

    def place_robot(self, x: float, y: float, yaw: float) -> None:
        """Put the robot at rest at world (x, y) metres, heading ``yaw`` radians."""
        self.world.place_robot(x, y, yaw)

    def place_ball(self, x: float, y: float) -> None:
        """Put the ball at rest at world (x, y) metres."""
        self.world.place_ball(x, y)

    def restore_start(self) -> None:
        """Back to the world's state at connect (see :meth:`SimWorld.restore_start`)."""
        self.world.restore_start()

    def ground_truth(self, vision: bool = False) -> dict[str, Any]:
        """Robot, ball and goal poses (see :meth:`SimWorld.ground_truth`)."""
        return self.world.ground_truth(vision=vision)


if TYPE_CHECKING:  # for mypy: SimHardware has every simulator control

    def _has_controls(hw: SimHardware) -> SimControls:
        return hw
