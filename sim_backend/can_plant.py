"""The simulated robot as the CAN plant ``sim``: what the emulated ODrive's motors
drive when ``can.emulate = true`` and ``can.emulate_plant = "sim"`` (the default).

:class:`hal.can.hardware.CanHardware` finds this by name through
:func:`hal.registry.can_plant` and steps the world in lockstep with the CAN frames;
hal itself never imports the simulator.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hal.camera import Camera
from sim_backend.camera import make_sim_cameras
from sim_backend.config import SimRunConfig
from sim_backend.world import SimWorld, load_world

__all__ = ["sim_plant"]


def sim_plant(config: SimRunConfig, seed: int) -> tuple[SimWorld, dict[str, Camera]]:
    """The world of ``sim.world`` (merged over ``sim_backend/world.toml``) seeded with
    ``seed``, not yet connected, and its two cameras."""
    path = config.sim.world or None  # None: sim_backend/world.toml
    world = SimWorld(load_world(path), seed)
    return world, make_sim_cameras(world)


if TYPE_CHECKING:  # for mypy: SimWorld is a hal.can.hardware.CoupledWorld
    from hal.registry import PlantFactory

    _as_registered: PlantFactory = sim_plant
