"""Simulated cameras: each reads its image from the :class:`SimWorld`'s renderer."""

from __future__ import annotations

import numpy as np

from hal.camera import Camera, now_ns
from hal.errors import ConfigError
from sim_backend.world import CAMERAS, SimWorld


class SimCamera(Camera):
    """Camera ``name`` ("wide" or "omni") of a sim world.

    ``connect()`` connects the world if nobody has yet (the world is shared, so
    ``close()`` leaves it running). Frames are stamped with ``time.time_ns()`` when
    rendered; the model is the world's (:meth:`SimWorld.camera_models`).
    """

    def __init__(self, name: str, world: SimWorld) -> None:
        if name not in CAMERAS:
            raise ConfigError(f"no sim camera {name!r}; known: {', '.join(CAMERAS)}")
        super().__init__(name, world.camera_models()[name])
        self.world = world

    def _connect(self) -> None:
        self.world.connect()

    def _read(self) -> tuple[np.ndarray, int]:
        image = self.world.render(self.name)
        return image, now_ns()

    def _close(self) -> None:
        """Nothing to release: the world belongs to the hardware bundle."""


def make_sim_cameras(world: SimWorld) -> dict[str, Camera]:
    """Both sim cameras of ``world`` (:class:`SimCamera`), as a hardware bundle's
    ``cameras`` (for backends that bring their own drive)."""
    return {name: SimCamera(name, world) for name in CAMERAS}
