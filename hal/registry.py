"""Backends by name, imported only when asked for.

So PyBullet is not loaded on the robot and python-can not in a pure-sim run.
"""

from __future__ import annotations

import importlib
from typing import Any

from hal.errors import BackendNotFoundError
from hal.hardware import Hardware

#: hardware backend name -> "module:factory"; the factory takes (config dict, seed).
HARDWARE_BACKENDS: dict[str, str] = {
    "sim": "sim_backend.hardware:SimHardware",
    "can": "hal.can.hardware:CanHardware",
}

#: camera backend name -> "module:class"
CAMERA_BACKENDS: dict[str, str] = {
    "sim": "sim_backend.camera:SimCamera",
    "opencv": "hal.opencv_camera:OpenCVCamera",
}


def _load(table: dict[str, str], kind: str, name: str) -> Any:
    try:
        target = table[name]
    except KeyError:
        raise BackendNotFoundError(
            f"no {kind} backend {name!r}; known: {', '.join(sorted(table))}"
        ) from None
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def open_hardware(name: str, config: dict[str, Any], seed: int) -> Hardware:
    """Create (not yet connected) the hardware backend ``name`` from the full config."""
    return _load(HARDWARE_BACKENDS, "hardware", name)(config, seed)


def camera_class(name: str) -> type:
    return _load(CAMERA_BACKENDS, "camera", name)
