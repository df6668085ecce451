"""Backends by name, imported only when asked for.

So PyBullet is not loaded on the robot and python-can not in a pure-sim run, and hal
imports none of its backends: a backend is a ``"module:attribute"`` string, imported
the first time its name is asked for.

Three kinds, each a table of built-in names plus an entry-point group (as python-can
finds its interfaces in ``can.interface``), so another package adds a backend by
declaring it in its own metadata::

    [project.entry-points."strata.hal_backends"]
    mybot = "mybot.hardware:MyBotHardware"

* hardware (``strata.hal_backends``): a :class:`~hal.hardware.Hardware` subclass or
  factory called with ``(run config, seed)``, chosen by ``hal.backend``;
* camera (``strata.camera_backends``): a class with
  ``from_config(name, table) -> Camera``, chosen by ``can.camera_backend``;
* CAN plant (``strata.can_plants``): what the emulated ODrive's motors drive, chosen
  by ``can.emulate_plant``: a factory called with ``(run config, seed)`` that
  returns ``(world, cameras)`` (see :class:`hal.can.hardware.CoupledWorld`).

The built-in names work without any installed metadata (a source checkout on
``PYTHONPATH``); where an entry point names a built-in, the built-in wins.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

from hal.camera import Camera
from hal.errors import BackendNotFoundError
from hal.hardware import Hardware

if TYPE_CHECKING:  # hal.can imports python-can, which hal alone must not load
    from hal.can.hardware import CoupledWorld

log = logging.getLogger(__name__)

HARDWARE_GROUP = "strata.hal_backends"
CAMERA_GROUP = "strata.camera_backends"
CAN_PLANT_GROUP = "strata.can_plants"

#: hardware backend name -> "module:factory"; the factory takes (run config, seed).
HARDWARE_BACKENDS: dict[str, str] = {
    "sim": "sim_backend.hardware:SimHardware",
    "can": "hal.can.hardware:CanHardware",
}

#: camera backend name -> "module:class" with ``from_config(name, table)``. The
#: simulator's cameras are not here: they render a world, so its hardware builds them.
CAMERA_BACKENDS: dict[str, str] = {
    "opencv": "hal.opencv_camera:OpenCVCamera",
}

#: CAN plant name -> "module:factory"; the factory takes (run config, seed) and returns
#: (world, cameras). ``"motor"`` (plain motor dynamics in the emulator) needs no entry.
CAN_PLANTS: dict[str, str] = {
    "sim": "sim_backend.can_plant:sim_plant",
}

_GROUPS = {"hardware": HARDWARE_GROUP, "camera": CAMERA_GROUP, "CAN plant": CAN_PLANT_GROUP}


class CameraFactory(Protocol):
    """What a camera backend is: a camera class built from its config table."""

    def from_config(self, name: str, d: dict[str, Any], /) -> Camera: ...


#: the first argument is the run config (``controller.config.StrataConfig``; each
#: backend declares what it reads of it as a Protocol, :class:`hal.config.RunConfig`)
HardwareFactory = Callable[[Any, int], Hardware]
PlantFactory = Callable[[Any, int], "tuple[CoupledWorld, dict[str, Camera]]"]


def backends(table: dict[str, str], group: str) -> dict[str, str]:
    """Name -> ``"module:attribute"``: the installed entry points of ``group`` under
    the built-in ``table`` (a built-in name is never replaced)."""
    out: dict[str, str] = {}
    for ep in importlib.metadata.entry_points(group=group):
        if ep.name in table and ep.value != table[ep.name]:
            log.warning(
                "entry point %s = %r in %s shadows a built-in backend; using %r",
                ep.name,
                ep.value,
                group,
                table[ep.name],
            )
        out[ep.name] = ep.value
    out.update(table)
    return out


def _load(table: dict[str, str], kind: str, name: str) -> Any:
    known = backends(table, _GROUPS[kind])
    try:
        target = known[name]
    except KeyError:
        raise BackendNotFoundError(
            f"no {kind} backend {name!r}; known: {', '.join(sorted(known))}"
        ) from None
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def open_hardware(name: str, config: Any, seed: int) -> Hardware:
    """Create (not yet connected) the hardware backend ``name`` from the full config."""
    factory: HardwareFactory = _load(HARDWARE_BACKENDS, "hardware", name)
    return factory(config, seed)


def camera_class(name: str) -> CameraFactory:
    """The camera backend ``name`` (a class with ``from_config(name, table)``)."""
    cls: CameraFactory = _load(CAMERA_BACKENDS, "camera", name)
    return cls


def can_plant(name: str) -> PlantFactory:
    """The CAN plant factory ``name``: ``(config, seed) -> (world, cameras)``."""
    factory: PlantFactory = _load(CAN_PLANTS, "CAN plant", name)
    return factory
