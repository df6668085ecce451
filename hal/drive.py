"""Two-wheel torque drive interface.

Torques are in newton-metres at the wheel, positive driving the robot forward.
Wheel angles in radians, angular velocities in rad/s, positive forward.

The base class owns what every backend must do the same way: clamping, rejecting
non-finite commands, the command watchdog (a command older than
``command_timeout_s`` stops the wheels by itself), the health state and re-arming.
A backend implements a few small private hooks.
"""

from __future__ import annotations

import abc
import enum
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from hal.coerce import Section, coerce, setting
from hal.errors import DriveFaultError, InvalidCommandError, NotConnectedError

log = logging.getLogger(__name__)


class DriveHealth(enum.StrEnum):
    """Where the drive is in its life."""

    STARTING = "starting"  # connecting, waiting for the hardware
    READY = "ready"  # accepts torque
    FAULT = "fault"  # stopped by a fault; refuses torque until rearm()
    STOPPED = "stopped"  # closed


class TimeoutAction(enum.StrEnum):
    """What a command timeout does after zeroing the torque."""

    IDLE = "idle"  # zero torque, then idle the axes (default; wheels coast)
    HOLD = "hold"  # zero torque, stay in closed loop (brakes better on a slope)


@dataclass(frozen=True)
class DriveConfig(Section):
    """Settings every drive backend share (the ``[hal.drive]`` table).

    torque_limit_nm: |torque| is clamped to this, N m at the wheel.
    command_timeout_s: a command older than this stops the wheels, s.
    timeout_action: "idle" or "hold", see :class:`TimeoutAction`.
    watchdog_period_s: how often the watchdog thread looks, s; 0 disables the thread
        (then the owner must call :meth:`WheelDrive.poll`).
    """

    WHERE = "hal.drive"

    torque_limit_nm: float = setting(0.6, gt=0)
    command_timeout_s: float = setting(0.2, gt=0)
    timeout_action: TimeoutAction = TimeoutAction.IDLE
    watchdog_period_s: float = setting(0.01, ge=0)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, where: str | None = None) -> DriveConfig:
        """From a (partial) ``[hal.drive]`` table; unknown keys, types and ranges checked."""
        return coerce(cls, {} if d is None else d, cls.WHERE if where is None else where)


@dataclass(frozen=True)
class WheelSample:
    """One wheel: angle rad, angular velocity rad/s, applied torque N m; and what a
    motor driver reports besides (None where the backend does not measure it): its bus
    voltage V and current A, motor and FET temperatures deg C, torque estimate N m at
    the wheel."""

    angle_rad: float = 0.0
    velocity_rad_s: float = 0.0
    torque_nm: float = 0.0
    bus_voltage_v: float | None = None
    bus_current_a: float | None = None
    motor_temp_c: float | None = None
    fet_temp_c: float | None = None
    torque_estimate_nm: float | None = None


@dataclass(frozen=True)
class WheelState:
    """Both wheels and the drive's health at ``stamp_ns`` (``time.time_ns()``)."""

    left: WheelSample
    right: WheelSample
    stamp_ns: int
    health: DriveHealth
    fault: str = ""  # human-readable reason while health is FAULT
    engaged: bool = False  # axes in closed loop (torque takes effect)
    bus: str = "ok"  # transport state as the backend sees it ("ok" when there is no bus)
    stats: dict[str, int] = field(default_factory=dict)


class WheelDrive(abc.ABC):
    """A two-wheel torque drive. Backends implement the ``_hooks``.

    Thread-safe: ``apply``, ``stop``, ``poll`` and ``fault`` may come from different
    threads (the peer's receive thread, the watchdog, a signal handler).
    """

    def __init__(
        self, config: DriveConfig | None = None, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.config = config or DriveConfig()
        self._clock = clock
        self._lock = threading.RLock()
        self._health = DriveHealth.STOPPED
        self._fault = ""
        self._engaged = False
        self._connected = False
        self._last_command: float | None = None  # clock() of the last accepted command
        self._applied = (0.0, 0.0)
        self._stats = {
            "commands": 0,
            "clamped": 0,
            "rejected_nonfinite": 0,
            "rejected_fault": 0,
            "timeouts": 0,
            "faults": 0,
        }
        self._watchdog: threading.Thread | None = None
        self._watchdog_stop = threading.Event()

    # -- life cycle -----------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def health(self) -> DriveHealth:
        return self._health

    @property
    def fault_reason(self) -> str:
        return self._fault

    @property
    def stats(self) -> dict[str, int]:
        return dict(self._stats)

    def connect(self) -> None:
        """Bring the drive up: backend start-up, then READY with zero torque."""
        if self._connected:
            return
        self._health = DriveHealth.STARTING
        self._connect()
        self._connected = True
        with self._lock:
            self._health = DriveHealth.READY
            self._safe_zero()
        if self.config.watchdog_period_s > 0:
            self._watchdog_stop.clear()
            self._watchdog = threading.Thread(
                target=self._watch, name=f"{type(self).__name__}-watchdog", daemon=True
            )
            self._watchdog.start()

    def close(self) -> None:
        """Zero torque, idle the axes, release the hardware."""
        if not self._connected:
            return
        self._watchdog_stop.set()
        if self._watchdog is not None and self._watchdog is not threading.current_thread():
            self._watchdog.join(timeout=1.0)
        with self._lock:
            try:
                self._safe_zero()
                self._set_engaged(False)
            finally:
                self._connected = False
                self._health = DriveHealth.STOPPED
                self._close()

    def __enter__(self) -> WheelDrive:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- commands -------------------------------------------------------------------
    def apply(self, left_nm: float, right_nm: float) -> tuple[float, float]:
        """Apply wheel torques (N m), clamped to the limit. Returns what was applied.

        Raises :class:`InvalidCommandError` for NaN / inf (nothing changes),
        :class:`DriveFaultError` while in FAULT, :class:`NotConnectedError` when closed.
        """
        if not self._connected:
            raise NotConnectedError("wheel drive is not connected; call connect() first")
        try:
            left, right = float(left_nm), float(right_nm)
        except (TypeError, ValueError):
            self._stats["rejected_nonfinite"] += 1
            raise InvalidCommandError(
                f"torque must be a number, got {left_nm!r}, {right_nm!r}"
            ) from None
        if not (math.isfinite(left) and math.isfinite(right)):
            self._stats["rejected_nonfinite"] += 1
            raise InvalidCommandError(f"torque must be finite, got {left!r}, {right!r}")
        lim = self.config.torque_limit_nm
        cl, cr = min(max(left, -lim), lim), min(max(right, -lim), lim)
        with self._lock:
            if self._health is DriveHealth.FAULT:
                self._stats["rejected_fault"] += 1
                raise DriveFaultError(f"drive in fault ({self._fault}); call rearm() to clear")
            if (cl, cr) != (left, right):
                self._stats["clamped"] += 1
            if not self._engaged:
                self._set_engaged(True)
            self._apply(cl, cr)
            self._applied = (cl, cr)
            self._last_command = self._clock()
            self._stats["commands"] += 1
        return cl, cr

    def stop(self) -> None:
        """Zero torque and idle the axes now. The next ``apply`` re-engages them."""
        with self._lock:
            if not self._connected:
                return
            self._safe_zero()
            self._set_engaged(False)
            self._last_command = None

    def fault(self, reason: str) -> None:
        """Stop both wheels and refuse torque until :meth:`rearm` (reason kept)."""
        with self._lock:
            if self._health is DriveHealth.FAULT and self._fault == reason:
                return
            log.error("wheel drive fault: %s; wheels stopped", reason)
            self._stats["faults"] += 1
            self._health = DriveHealth.FAULT
            self._fault = reason
            if self._connected:
                self._safe_zero()
                self._set_engaged(False)
            self._last_command = None

    def rearm(self) -> None:
        """Clear errors (backend and our own) and return to READY, torque zero."""
        with self._lock:
            if not self._connected:
                raise NotConnectedError("wheel drive is not connected")
            self._clear_errors()
            self._health = DriveHealth.READY
            self._fault = ""
            self._safe_zero()
            log.info("wheel drive re-armed")

    def poll(self) -> None:
        """One watchdog look: command timeout and backend health. Called by the
        watchdog thread, or by the owner when ``watchdog_period_s`` is 0."""
        with self._lock:
            if not self._connected:
                return
            reason = self._check_health()
            if reason:
                self.fault(reason)
                return
            last = self._last_command
            if last is not None and self._clock() - last > self.config.command_timeout_s:
                self._on_timeout()

    def expire_command(self) -> None:
        """Treat the last command as timed out now (a lockstep world whose tick passed
        without a command): the timeout action runs as if the clock had run out."""
        with self._lock:
            if self._connected and self._last_command is not None:
                self._on_timeout()

    def state(self) -> WheelState:
        """Read both wheels now."""
        if not self._connected:
            raise NotConnectedError("wheel drive is not connected; call connect() first")
        left, right = self._read_state()
        return WheelState(
            left,
            right,
            time.time_ns(),
            self._health,
            self._fault,
            self._engaged,
            self._bus_state(),
            self.stats,
        )

    @property
    def applied(self) -> tuple[float, float]:
        """The torques (N m) last applied."""
        return self._applied

    @property
    def command_age_s(self) -> float | None:
        last = self._last_command
        return None if last is None else self._clock() - last

    # -- internals ------------------------------------------------------------------
    def _on_timeout(self) -> None:
        log.warning(
            "no wheel command for %.0f ms: stopping the wheels (%s)",
            self.config.command_timeout_s * 1e3,
            self.config.timeout_action.value,
        )
        self._stats["timeouts"] += 1
        self._safe_zero()
        if self.config.timeout_action is TimeoutAction.IDLE:
            self._set_engaged(False)
        self._last_command = None

    def _safe_zero(self) -> None:
        self._apply(0.0, 0.0)
        self._applied = (0.0, 0.0)

    def _set_engaged(self, on: bool) -> None:
        if on != self._engaged:
            self._engage(on)
            self._engaged = on

    def _watch(self) -> None:
        period = self.config.watchdog_period_s
        while not self._watchdog_stop.wait(period):
            try:
                self.poll()
            except Exception:  # the watchdog must outlive any backend error
                log.exception("wheel drive watchdog: poll failed; faulting the drive")
                try:
                    self.fault("watchdog poll failed")
                except Exception:
                    log.exception("could not fault the drive")

    # -- backend hooks --------------------------------------------------------------
    @abc.abstractmethod
    def _connect(self) -> None:
        """Open the hardware; raise on failure."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release the hardware (torque is already zero and axes idle)."""

    @abc.abstractmethod
    def _apply(self, left_nm: float, right_nm: float) -> None:
        """Send torques already clamped and checked."""

    @abc.abstractmethod
    def _read_state(self) -> tuple[WheelSample, WheelSample]:
        """Latest wheel angle / velocity / torque."""

    def _engage(self, on: bool) -> None:
        """Enter (True) or leave (False) closed-loop torque control. Default: nothing."""

    def _check_health(self) -> str | None:
        """A human-readable fault reason, or None when healthy. Default: healthy."""
        return None

    def _clear_errors(self) -> None:
        """Clear the hardware's latched errors. Default: nothing."""

    def _bus_state(self) -> str:
        return "ok"
