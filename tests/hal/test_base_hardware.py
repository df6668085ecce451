"""hal.hardware through fakes: the bundle's life cycle, the wall-clock ``advance`` of a
real robot, the simulator controls protocol; and the registry's lookups."""

from __future__ import annotations

import time

import pytest

from hal.errors import BackendNotFoundError, CameraError
from hal.hardware import Hardware, SimControls
from hal.registry import open_hardware
from tests.fakes import FakeCamera, FakeDrive, FakeHardware, FakeSim


def test_connect_and_close_reach_every_camera_and_the_drive() -> None:
    a, b, d = FakeCamera("a"), FakeCamera("b"), FakeDrive()
    with FakeHardware(cameras={"a": a, "b": b}, drive=d) as hw:
        assert a.is_connected and b.is_connected and d.is_connected
        assert hw.cameras["a"].read().camera == "a"
    assert not (a.is_connected or b.is_connected or d.is_connected)
    assert d.calls[-1] == ("close",)


def test_close_closes_the_cameras_even_when_the_drive_fails_and_raises_the_first_error() -> None:
    class BadDrive(FakeDrive):
        def _close(self) -> None:
            raise OSError("drive stuck")

    a, b = FakeCamera("a"), FakeCamera("b")
    b.fail_close = True
    hw = FakeHardware(cameras={"a": a, "b": b}, drive=BadDrive())
    hw.connect()
    with pytest.raises(OSError, match="drive stuck"):
        hw.close()
    assert a.calls[-1] == "close" and b.calls[-1] == "close"
    assert not a.is_connected


def test_a_camera_that_cannot_open_fails_connect() -> None:
    hw = FakeHardware(cameras={"a": FakeCamera("a", fail_connect=True)})
    with pytest.raises(CameraError, match="cannot open"):
        hw.connect()


def test_advance_keeps_the_period_on_the_wall_clock() -> None:
    with FakeHardware(period_s=0.02) as hw:
        assert not hw.lockstep
        t0 = time.monotonic()
        for _ in range(10):
            hw.advance()
        elapsed = time.monotonic() - t0
    assert hw.tick == 10 and hw.sim_time_ns == 200_000_000
    assert 0.18 < elapsed < 0.6  # 10 periods; generous above for a loaded machine


def test_a_late_advance_does_not_catch_up_with_a_burst() -> None:
    with FakeHardware(period_s=0.03) as hw:
        hw.advance()
        time.sleep(0.15)  # five periods late
        t0 = time.monotonic()
        hw.advance()  # late: returns at once and restarts the schedule from now
        t1 = time.monotonic()
        hw.advance()  # so the next one waits a whole period again
        t2 = time.monotonic()
    assert t1 - t0 < 0.02
    assert t2 - t1 > 0.02


def test_sim_time_counts_periods() -> None:
    hw = FakeHardware(period_s=1 / 30)
    hw.tick = 3
    assert hw.sim_time_ns == round(3 * 1e9 / 30)


def test_a_real_robot_has_no_ground_truth_and_no_simulator_controls() -> None:
    hw = FakeHardware()
    assert hw.ground_truth() is None
    assert not isinstance(hw, SimControls)


def test_simulator_controls_are_recognised_by_shape() -> None:
    sim = FakeSim()
    assert isinstance(sim, SimControls) and isinstance(sim, Hardware)
    sim.place_robot(1.0, -0.5, 0.3)
    sim.place_ball(0.2, 0.1)
    g = sim.ground_truth()
    assert g["robot"] == {"x": 1.0, "y": -0.5, "yaw": 0.3} and g["ball"] == {"x": 0.2, "y": 0.1}
    sim.restore_start()
    assert sim.ground_truth()["robot"] == {"x": 0.0, "y": 0.0, "yaw": 0.0}

    class PlaceOnly:
        def place_robot(self, x: float, y: float, yaw: float) -> None: ...

    assert not isinstance(PlaceOnly(), SimControls)  # all four, not just one


def test_a_bundle_without_cameras_or_drive_connects_and_closes() -> None:
    with Hardware(0.01) as hw:  # what a subclass starts from
        assert hw.cameras == {} and hw.drive is None and hw.tick == 0
        hw.advance()
        assert hw.tick == 1


def test_an_unknown_backend_names_the_known_ones() -> None:
    with pytest.raises(BackendNotFoundError, match=r"no hardware backend 'warp'.*can.*sim"):
        open_hardware("warp", {}, 0)
