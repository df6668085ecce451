"""Fakes of the hal interfaces, for testing what the base classes own (and the code
above them) without PyBullet or a CAN bus. Tests only: no production module imports
this (tests/test_boundaries.py checks).

Each fake implements the backend hooks and no more, records what the base class asked
of it, and can be told to misbehave, so a test sees exactly what the base class did:

* :class:`FakeCamera`: frames from a list or a function, a wrong shape or a failing
  device on demand.
* :class:`FakeDrive`: a wheel drive whose wheels follow the torque, on a clock the test
  moves (:class:`ManualClock`), with a settable health fault and failing hooks.
* :class:`FakeHardware`: cameras plus drive on the base class's wall-clock ``advance``.
* :class:`FakeSim`: a FakeHardware with the simulator's controls (:class:`SimControls`);
  :func:`fake_hardware` builds a FakeHardware as a registered backend would be.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from hal.camera import Camera, CameraModel, PinholeModel
from hal.config import RunConfig
from hal.drive import DriveConfig, WheelDrive, WheelSample
from hal.errors import CameraError
from hal.hardware import Hardware


class ManualClock:
    """A monotonic clock in seconds that moves only when the test says so."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt_s: float) -> None:
        self.t += dt_s


def small_model(width: int = 8, height: int = 6) -> PinholeModel:
    """A tiny pinhole model (90 x 60 degrees) for fake images."""
    return PinholeModel.from_fov(width, height, 90.0, 60.0)


class FakeCamera(Camera):
    """A camera whose frames are ``images`` in turn (then the last one again), or
    ``make(seq)`` if given, else a uniform image of value ``seq % 256``.

    ``stamp_ns`` is the capture time it reports (default 1000 * read count).
    ``fail_reads``: so many reads raise :class:`CameraError` first (a flaky device).
    ``calls`` records the hooks in order: "connect", "read", "close".
    """

    def __init__(
        self,
        name: str = "cam",
        model: CameraModel | None = None,
        *,
        images: Sequence[np.ndarray] = (),
        make: Callable[[int], np.ndarray] | None = None,
        fail_reads: int = 0,
        fail_connect: bool = False,
    ) -> None:
        super().__init__(name, model or small_model())
        self.images = list(images)
        self.make = make
        self.fail_reads = fail_reads
        self.fail_connect = fail_connect
        self.fail_close = False
        self.calls: list[str] = []
        self.reads = 0

    @classmethod
    def from_config(cls, name: str, d: dict[str, Any]) -> FakeCamera:
        """As a camera backend (``can.camera_backend``): ``width`` / ``height`` keys."""
        return cls(name, small_model(int(d.get("width", 8)), int(d.get("height", 6))))

    def _connect(self) -> None:
        self.calls.append("connect")
        if self.fail_connect:
            raise CameraError(f"fake camera {self.name!r} cannot open")

    def _read(self) -> tuple[np.ndarray, int]:
        self.calls.append("read")
        n = self.reads
        self.reads += 1
        if self.fail_reads > 0:
            self.fail_reads -= 1
            raise CameraError(f"fake camera {self.name!r}: no frame")
        if self.make is not None:
            image = self.make(n)
        elif self.images:
            image = self.images[min(n, len(self.images) - 1)]
        else:
            m = self.model
            image = np.full((m.height, m.width, 3), n % 256, dtype=np.uint8)
        return image, 1000 * (n + 1)

    def _close(self) -> None:
        self.calls.append("close")
        if self.fail_close:
            raise CameraError(f"fake camera {self.name!r} did not close")


class FakeDrive(WheelDrive):
    """Two wheels whose velocity is ``gain`` times the applied torque (rad/s per N m),
    their angle integrated on the clock. Records every hook call in ``calls``
    (``("apply", l, r)``, ``("engage", on)``, ``("connect",)``, ``("close",)``,
    ``("clear",)``) and the torques sent in ``sent``.

    ``health_fault``: what ``_check_health`` reports (None = healthy);
    ``raise_in_health``: ``_check_health`` raises (a broken backend);
    ``bus``: the transport state it reports.
    """

    def __init__(
        self,
        config: DriveConfig | None = None,
        clock: Callable[[], float] | None = None,
        *,
        gain: float = 10.0,
    ) -> None:
        self.clock = clock or ManualClock()
        super().__init__(config or DriveConfig(watchdog_period_s=0.0), self.clock)
        self.gain = gain
        self.calls: list[tuple[Any, ...]] = []
        self.sent: list[tuple[float, float]] = []
        self.health_fault: str | None = None
        self.raise_in_health = False
        self.fail_connect = False
        self.bus = "ok"
        self._angle = [0.0, 0.0]
        self._torque = (0.0, 0.0)
        self._t_last = self.clock()

    def _integrate(self) -> None:
        t = self.clock()
        dt, self._t_last = t - self._t_last, t
        for i in range(2):
            self._angle[i] += self.gain * self._torque[i] * dt

    def _connect(self) -> None:
        self.calls.append(("connect",))
        if self.fail_connect:
            raise OSError("fake drive: no hardware")

    def _close(self) -> None:
        self.calls.append(("close",))

    def _apply(self, left_nm: float, right_nm: float) -> None:
        self._integrate()
        self.calls.append(("apply", left_nm, right_nm))
        self.sent.append((left_nm, right_nm))
        self._torque = (left_nm, right_nm)

    def _read_state(self) -> tuple[WheelSample, WheelSample]:
        self._integrate()
        tl, tr = self._torque
        return (
            WheelSample(self._angle[0], self.gain * tl, tl),
            WheelSample(self._angle[1], self.gain * tr, tr),
        )

    def _engage(self, on: bool) -> None:
        self.calls.append(("engage", on))

    def _check_health(self) -> str | None:
        if self.raise_in_health:
            raise RuntimeError("fake drive: health read failed")
        return self.health_fault

    def _clear_errors(self) -> None:
        self.calls.append(("clear",))
        self.health_fault = None

    def _bus_state(self) -> str:
        return self.bus


class FakeHardware(Hardware):
    """``cameras`` and ``drive`` on the base class's wall clock (``advance`` sleeps to
    the next period). ``calls`` records connect / close of the bundle itself."""

    def __init__(
        self,
        period_s: float = 0.02,
        cameras: dict[str, Camera] | None = None,
        drive: WheelDrive | None = None,
    ) -> None:
        super().__init__(period_s)
        self.cameras = dict(cameras) if cameras is not None else {"cam": FakeCamera("cam")}
        self.drive = drive if drive is not None else FakeDrive()


class FakeSim(FakeHardware):
    """A FakeHardware that also has the simulator's controls: a robot and a ball that
    stay where they are put (no physics)."""

    lockstep = True

    def __init__(self, period_s: float = 0.02) -> None:
        super().__init__(period_s)
        self.start = {"robot": (0.0, 0.0, 0.0), "ball": (1.0, 0.0)}
        self.robot = self.start["robot"]
        self.ball = self.start["ball"]

    def advance(self) -> None:
        self.tick += 1  # lockstep: no sleeping

    def place_robot(self, x: float, y: float, yaw: float) -> None:
        self.robot = (x, y, yaw)

    def place_ball(self, x: float, y: float) -> None:
        self.ball = (x, y)

    def restore_start(self) -> None:
        self.robot, self.ball = self.start["robot"], self.start["ball"]

    def ground_truth(self, vision: bool = False) -> dict[str, Any]:
        x, y, yaw = self.robot
        return {
            "time_s": self.sim_time_ns / 1e9,
            "robot": {"x": x, "y": y, "yaw": yaw},
            "ball": {"x": self.ball[0], "y": self.ball[1]},
            "goal": {"x": 2.0, "y": 0.0},
        }


def fake_hardware(config: RunConfig, seed: int) -> FakeHardware:
    """A hardware backend factory (``(run config, seed)``, as the registry calls it): a
    FakeHardware at ``hal.period_s``."""
    return FakeHardware(config.hal.period_s)
