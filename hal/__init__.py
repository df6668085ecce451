"""Hardware abstraction layer: camera and two-wheel torque drive interfaces.

Imports neither PyBullet nor python-can, nor any backend: backends load lazily by
name (:mod:`hal.registry`, built-in names plus entry points).
"""

from hal.camera import Camera, CameraModel, Frame, OmniMirrorModel, PinholeModel
from hal.drive import DriveConfig, DriveHealth, TimeoutAction, WheelDrive, WheelSample, WheelState
from hal.errors import StrataError
from hal.hardware import Hardware, SimControls
from hal.registry import open_hardware

__all__ = [
    "Camera",
    "CameraModel",
    "DriveConfig",
    "DriveHealth",
    "Frame",
    "Hardware",
    "OmniMirrorModel",
    "PinholeModel",
    "SimControls",
    "StrataError",
    "TimeoutAction",
    "WheelDrive",
    "WheelSample",
    "WheelState",
    "open_hardware",
]
