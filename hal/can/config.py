"""The ``[can]`` table: the CAN bus and the two ODrive axes (:class:`CanDriveConfig`),
plus what the ``can`` hardware backend reads besides (:class:`CanConfig`).

Checked by the one coercer (:mod:`hal.coerce`). Imports neither python-can nor the
protocol, so the run config loads where python-can is not installed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hal.coerce import Section, setting

#: CANSimple node ids are 6 bits (``hal.can.protocol.MAX_NODE_ID``, a test checks)
MAX_NODE_ID = 0x3F


def _node_ids(v: tuple[int, int]) -> str | None:
    ok = v[0] != v[1] and all(0 <= n <= MAX_NODE_ID for n in v)
    return None if ok else f"two different ids in 0..{MAX_NODE_ID} [left, right]"


def _direction(v: tuple[int, int]) -> str | None:
    return None if all(d in (1, -1) for d in v) else "+1 or -1 per wheel [left, right]"


def _watchdog(v: float) -> str | None:
    return None if v == 0 or v >= 0.1 else "0 (off) or >= 0.1 s"


def _name(v: str) -> str | None:
    return None if v else "a non-empty name"


@dataclass
class CanDriveConfig(Section):
    """CAN-side settings of the drive (keys of the ``[can]`` table).

    interface, channel: python-can bus (``socketcan``/``can0`` on the robot, ``virtual``
        in tests). bitrate: bit/s (socketcan takes it from ``ip link``; kept for the
        interfaces that set it themselves).
    node_ids: ODrive node ids of the (left, right) axes.
    direction: +1/-1 per wheel, from "robot forward" to the motor's positive direction.
    gear_ratio: motor turns per wheel turn. wheel_radius_m: for the linear speeds.
    heartbeat_period_s: the ODrives' heartbeat period (heartbeat_msg_rate_ms / 1000).
    heartbeat_missing_periods: heartbeats missed before the drive faults.
    encoder_timeout_s: encoder estimates older than this fault the drive (the wheel
        state would be frozen; the ODrives send them every encoder_msg_rate_ms).
    setpoint_period_s: resend period of the torque setpoint while engaged.
    startup_timeout_s: how long connect() waits for heartbeats and closed loop.
    tx_retry_s: how long a send into a full queue is retried before it is dropped.
    reopen_backoff_s, reopen_backoff_max_s: first and longest pause between bus reopens.
    stop_margin_s: the tx loop zeroes a setpoint this long before the command's age
        reaches the drive's command_timeout_s (covers thread wake-up and bus time).
    telemetry_period_s: period of the temperature / bus / torque requests; 0: none.
    velocity_limit_rev_s, current_limit_a: sent with Set_Limits at start-up when both
        are > 0 (motor rev/s, A); 0 keeps the ODrive's own limits.
    flat_endpoints: path of the ``flat_endpoints.json`` of the ODrives' firmware (from
        ODrive's release page): with it, start-up sets the ODrive's own watchdog through
        SDO (``axis0.config.watchdog_timeout`` = odrive_watchdog_s, then
        ``axis0.config.enable_watchdog``); "" leaves it as configured on the ODrive.
    odrive_watchdog_s: the ODrive's watchdog timeout, s (0: disable it; else >= 0.1,
        since the drive feeds it every 50 ms while idle).
    """

    WHERE = "can"

    interface: str = setting("socketcan", check=_name)
    channel: str = "can0"
    bitrate: int = setting(500000, gt=0)
    node_ids: tuple[int, int] = setting((0, 1), check=_node_ids)
    direction: tuple[int, int] = setting((1, -1), check=_direction)
    gear_ratio: float = setting(1.0, gt=0)
    wheel_radius_m: float = setting(0.05, gt=0)
    heartbeat_period_s: float = setting(0.1, gt=0)
    heartbeat_missing_periods: float = setting(3.0, gt=0)
    encoder_timeout_s: float = setting(0.5, gt=0)
    setpoint_period_s: float = setting(0.01, gt=0)
    startup_timeout_s: float = setting(3.0, gt=0)
    tx_retry_s: float = setting(0.01, ge=0)
    reopen_backoff_s: float = setting(0.05, gt=0)
    reopen_backoff_max_s: float = setting(2.0, gt=0)
    stop_margin_s: float = setting(0.02, ge=0)
    telemetry_period_s: float = setting(0.5, ge=0)
    velocity_limit_rev_s: float = setting(0.0, ge=0)
    current_limit_a: float = setting(0.0, ge=0)
    flat_endpoints: str = ""
    odrive_watchdog_s: float = setting(0.3, check=_watchdog)

    @classmethod
    def from_dict(cls, d: Any, where: str | None = None) -> Any:
        """This class's keys of ``d`` (the ``[can]`` table), checked; the other keys are
        the caller's (:class:`CanConfig` checks the whole table)."""
        if cls is not CanDriveConfig:
            return super().from_dict(d, where)
        known = cls.__dataclass_fields__
        return super().from_dict({k: v for k, v in (d or {}).items() if k in known}, where)

    def drive_config(self) -> CanDriveConfig:
        """Only the drive's settings (for :class:`hal.can.drive.CanWheelDrive`)."""
        names = CanDriveConfig.__dataclass_fields__
        return CanDriveConfig(**{n: getattr(self, n) for n in names})


def _default_cameras() -> dict[str, dict[str, Any]]:
    return {"wide": {"source": ""}, "omni": {"source": ""}}


@dataclass
class CanConfig(CanDriveConfig):
    """The whole ``[can]`` table: :class:`CanDriveConfig`'s keys and

    emulate: run an emulated ODrive on the bus (virtual interface only).
    emulate_plant: the emulator's wheels, "sim" (the PyBullet robot) or "motor".
    emulator_watchdog_s: the emulated ODrive's own watchdog, s.
    camera_backend: cameras of a real robot (with emulate the simulator's are used).
    cameras: ``[can.cameras.<name>]`` tables, each the camera backend's own settings
        (``source`` plus the camera model; checked by the backend when it opens them,
        :meth:`hal.opencv_camera.OpenCVCamera.from_config`).
    """

    emulate: bool = False
    emulate_plant: str = setting("sim", check=_name)  # "motor" or a plant in hal.registry
    emulator_watchdog_s: float = setting(0.5, gt=0)
    camera_backend: str = setting("opencv", check=_name)
    cameras: dict[str, dict[str, Any]] = setting(default_factory=_default_cameras)
