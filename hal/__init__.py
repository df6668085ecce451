"""Hardware abstraction layer: camera and two-wheel torque drive interfaces.

Imports neither PyBullet nor python-can; backends load lazily by name
(:mod:`hal.registry`).
"""

from hal.camera import Camera, CameraModel, Frame, OmniMirrorModel, PinholeModel
from hal.drive import DriveConfig, DriveHealth, TimeoutAction, WheelDrive, WheelSample, WheelState
from hal.errors import StrataError
from hal.hardware import Hardware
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
    "StrataError",
    "TimeoutAction",
    "WheelDrive",
    "WheelSample",
    "WheelState",
    "open_hardware",
]
