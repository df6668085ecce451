"""The hardware backend ``can``: two ODrive axes over CAN plus OpenCV cameras, or the
whole CAN path against the simulator.

* Real robot (``emulate = false``): :class:`~hal.can.drive.CanWheelDrive` on
  ``can.interface``/``can.channel``, cameras from ``[can.cameras.<name>]`` through
  :class:`hal.opencv_camera.OpenCVCamera`; ``advance()`` sleeps to the next period.
* Emulated (``interface = "virtual"``, ``emulate = true``): an
  :class:`~hal.can.emulator.EmulatedODrive` answers on the same virtual channel in this
  process. With ``emulate_plant = "sim"`` (default) its motors are the simulated
  robot's wheels: ``advance()`` hands the torques the emulated ODrive received to the
  PyBullet world, steps it one period (lockstep) and gives the wheel encoders back to
  the emulator, whose frames and the drive's setpoint loop run on their own threads in
  wall time; cameras are the simulator's. ``emulate_plant = "motor"`` uses plain motor
  dynamics instead (no PyBullet), for tests and the bench.

Neither the world nor the cameras are imported here: ``emulate_plant`` and
``camera_backend`` are names looked up in :mod:`hal.registry` (the simulator's plant
is ``sim_backend.can_plant``), so hal stays the leaf that backends build on. What this
module needs of a world is :class:`CoupledWorld`.
"""

from __future__ import annotations

import logging
import math
import signal
import struct
import threading
import time
from collections.abc import Callable
from types import FrameType
from typing import TYPE_CHECKING, Any, Protocol

from hal.camera import Camera
from hal.can.config import CanConfig, CanDriveConfig
from hal.can.drive import CanWheelDrive
from hal.can.emulator import EmulatedODrive, ExternalPlant, MotorPlant
from hal.can.protocol import AxisState
from hal.drive import WheelSample
from hal.errors import BackendNotFoundError, ConfigError
from hal.hardware import Hardware
from hal.registry import PlantFactory, camera_class, can_plant

if TYPE_CHECKING:
    from hal.config import RunConfig

log = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi
#: how long a coupled advance() waits for the frames of this tick to cross the bus
SYNC_TIMEOUT_S = 0.05

#: keys of [can] this backend reads besides :class:`CanDriveConfig`'s
EXTRA_KEYS = set(CanConfig.__dataclass_fields__) - set(CanDriveConfig.__dataclass_fields__)


class CoupledWorld(Protocol):
    """A simulated robot whose wheels the emulated ODrive's motors drive, stepped in
    lockstep by :meth:`CanHardware.advance` (``sim_backend.world.SimWorld`` is one).
    Torques in N m and wheel states at the wheel, positive forward; time in seconds."""

    @property
    def wheels_engaged(self) -> bool: ...

    def connect(self) -> None: ...

    def close(self) -> None: ...

    def set_wheels_engaged(self, on: bool) -> None: ...

    def set_wheel_torques(self, left_nm: float, right_nm: float) -> None: ...

    def step(self, period_s: float) -> None: ...

    def wheel_states(self) -> tuple[WheelSample, WheelSample]: ...

    def ground_truth(self, vision: bool = False) -> dict[str, Any]: ...


class CanHardware(Hardware):
    """``CanHardware(config, seed)`` from the whole merged config (see module doc)."""

    def __init__(self, config: RunConfig, seed: int) -> None:
        super().__init__(config.hal.period_s)
        self.can_config = cc = config.can
        self.seed = int(seed)
        self.emulate = cc.emulate
        self.emulator: EmulatedODrive | None = None
        self.world: CoupledWorld | None = None
        self._plant: ExternalPlant | None = None
        if self.emulate:
            if cc.interface != "virtual":
                raise ConfigError(
                    f"can.emulate needs can.interface = 'virtual' (got {cc.interface!r}): "
                    "an emulated ODrive on a real bus would fight the real ones"
                )
            plant_kind = cc.emulate_plant
            if plant_kind != "motor":
                make_world = _plant_factory(plant_kind)
                self._plant = ExternalPlant(2)
                self.world, self.cameras = make_world(config, self.seed)
                self.lockstep = True
            plant = self._plant or MotorPlant(2)
            self.emulator = EmulatedODrive(
                cc.channel,
                cc.node_ids,
                interface="virtual",
                plant=plant,
                heartbeat_period_s=cc.heartbeat_period_s,
                watchdog_timeout_s=cc.emulator_watchdog_s,
                seed=self.seed,
            )
        self.drive = CanWheelDrive(cc, config.hal.drive)
        if not self.cameras:
            self.cameras = self._make_cameras(cc)
        self._old_sigterm: Any = None
        #: coupled ticks whose frames did not cross within SYNC_TIMEOUT_S
        self.sync_misses = 0

    # -- life cycle ---------------------------------------------------------------------
    def connect(self) -> None:
        """Start the emulator (if any) and the world, then cameras and drive. In the main
        thread, if SIGTERM has no handler yet, it is turned into SystemExit so that
        ``with`` blocks and ``close()`` run (zero torque, then idle) when systemd stops
        the peer."""
        if self.world is not None:
            self.world.connect()
        if self.emulator is not None:
            self.emulator.start()
        try:
            super().connect()
        except BaseException:
            self._close_emulation()
            raise
        # Only where nobody handles SIGTERM yet: a peer that installs its own handler
        # (to stop its loop and leave its ``with`` block) keeps it.
        if (
            threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
        ):
            self._old_sigterm = signal.signal(signal.SIGTERM, _sigterm_to_exit)

    def close(self) -> None:
        try:
            super().close()
        finally:
            self._close_emulation()
            if (
                self._old_sigterm is not None
                and threading.current_thread() is threading.main_thread()
            ):
                signal.signal(signal.SIGTERM, self._old_sigterm)
                self._old_sigterm = None

    def advance(self) -> None:
        """Coupled to the simulator: torques the emulated ODrive applies -> wheel torques
        -> one world step of ``period_s`` -> wheel encoders back to the emulator. Else
        sleep to the next period."""
        if self._plant is None:
            super().advance()
            return
        cc = self.can_config
        assert self.emulator is not None and isinstance(self.drive, CanWheelDrive)
        assert self.world is not None
        emulator, drive, world = self.emulator, self.drive, self.world
        # Lockstep through the CAN path: the step uses the setpoint that is on its way,
        # and the next tick reads the encoders of this step, not whatever frame the
        # threads happened to deliver in time. So a run repeats with the same seed.
        want = [_f32(t) for t in self.drive.motor_setpoint_nm]
        if not _wait_until(lambda: emulator.input_torques() == want, SYNC_TIMEOUT_S):
            self.sync_misses += 1
        motor = self._plant.torques()
        # motor torque = direction * wheel torque / gear ratio, so wheel = motor * d * G
        wheel = [motor[i] * cc.direction[i] * cc.gear_ratio for i in range(2)]
        # An idle ODrive axis makes no torque and lets the wheel turn freely: the sim's
        # disengaged motors. An idle axis's torque is already 0 in the plant.
        engaged = any(emulator.axis(n).state == AxisState.CLOSED_LOOP_CONTROL for n in cc.node_ids)
        if engaged != world.wheels_engaged:
            world.set_wheels_engaged(engaged)
        world.set_wheel_torques(wheel[0], wheel[1])
        world.step(self.period_s)
        est = []
        for i, ws in enumerate(world.wheel_states()):
            k = cc.direction[i] * cc.gear_ratio / TWO_PI
            self._plant.set_estimate(i, ws.angle_rad * k, ws.velocity_rad_s * k)
            est.append((_f32(ws.angle_rad * k), _f32(ws.velocity_rad_s * k)))
        emulator.publish_encoders()
        if not _wait_until(lambda: drive.encoder_estimates() == est, SYNC_TIMEOUT_S):
            self.sync_misses += 1
        self.tick += 1

    def ground_truth(self, vision: bool = False) -> dict[str, Any] | None:
        """Poses from the coupled world (see :meth:`CoupledWorld.ground_truth`); None on
        a real robot or with the plain motor plant."""
        if self.world is None:
            return None
        return self.world.ground_truth(vision=vision)

    # -- internals ----------------------------------------------------------------------
    def _make_cameras(self, cc: CanConfig) -> dict[str, Camera]:
        cams = cc.cameras  # an open table: each camera's table is its backend's
        try:
            camera_cls = camera_class(cc.camera_backend)
        except BackendNotFoundError as exc:
            raise ConfigError(f"can.camera_backend: {exc}") from None

        out = {}
        for name, d in cams.items():
            if not isinstance(d, dict):
                raise ConfigError(f"can.cameras.{name} must be a table, got {d!r}")
            if str(d.get("source", "")).strip() == "":
                continue  # an empty source leaves that camera out
            out[name] = camera_cls.from_config(name, d)
        return out

    def _close_emulation(self) -> None:
        if self.emulator is not None:
            self.emulator.stop()
        if self.world is not None:
            try:
                self.world.close()
            except Exception:
                log.exception("closing the simulated world failed")


def _plant_factory(name: object) -> PlantFactory:
    """The registered CAN plant ``name`` (hal.registry), as a config error if unknown
    or if its backend cannot be imported (the simulator's needs PyBullet)."""
    try:
        return can_plant(str(name))
    except BackendNotFoundError as exc:
        raise ConfigError(
            f"can.emulate_plant must be 'motor' or a registered plant, got {name!r} ({exc})"
        ) from None
    except ImportError as exc:
        raise ConfigError(
            f"can.emulate_plant = {name!r} needs its backend: {exc}; "
            "use emulate_plant = 'motor' without it"
        ) from exc


def _f32(x: float) -> float:
    """``x`` as it comes out of a CAN frame (IEEE-754 single precision)."""
    value: float = struct.unpack("<f", struct.pack("<f", x))[0]
    return value


def _wait_until(cond: Callable[[], bool], timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.0002)  # sleeping releases the GIL for the threads that deliver
    return True


def _sigterm_to_exit(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)
