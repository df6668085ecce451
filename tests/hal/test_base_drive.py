"""hal.drive's WheelDrive through a fake backend: what every backend gets from the base
class (validate, clamp, count, return what was applied; the command timeout; faults
and re-arming; the watchdog thread), with no simulator or bus behind it."""

from __future__ import annotations

import math
import time

import pytest

from hal.drive import DriveConfig, DriveHealth, WheelDrive
from hal.errors import DriveFaultError, InvalidCommandError, NotConnectedError
from tests.fakes import FakeDrive, ManualClock
from tests.util import wait_until


def _drive(**cfg: float | str) -> FakeDrive:
    kw: dict[str, float | str] = {"watchdog_period_s": 0.0, **cfg}
    return FakeDrive(DriveConfig(**kw))  # type: ignore[arg-type]


def test_connect_starts_ready_at_zero_torque_disengaged() -> None:
    d = _drive()
    assert d.health is DriveHealth.STOPPED and not d.is_connected
    d.connect()
    assert d.health is DriveHealth.READY and d.is_connected
    assert d.calls == [("connect",), ("apply", 0.0, 0.0)]
    st = d.state()
    assert st.health is DriveHealth.READY and not st.engaged and st.bus == "ok"
    d.connect()  # a second connect does nothing
    assert d.calls.count(("connect",)) == 1


def test_nothing_works_before_connect() -> None:
    d = _drive()
    with pytest.raises(NotConnectedError):
        d.apply(0.1, 0.1)
    with pytest.raises(NotConnectedError):
        d.state()
    with pytest.raises(NotConnectedError):
        d.rearm()
    d.stop()  # harmless
    d.poll()
    assert d.calls == []


def test_apply_engages_once_sends_and_returns_the_torques() -> None:
    with _drive() as d:
        assert d.apply(0.1, -0.2) == (0.1, -0.2)
        assert d.apply(0.3, 0.0) == (0.3, 0.0)
        assert d.calls[2:] == [("engage", True), ("apply", 0.1, -0.2), ("apply", 0.3, 0.0)]
        assert d.applied == (0.3, 0.0)
        assert d.stats["commands"] == 2 and d.stats["clamped"] == 0
        st = d.state()
        assert st.engaged and st.left.torque_nm == 0.3 and st.stats["commands"] == 2


def test_torque_is_clamped_to_the_limit_and_counted() -> None:
    with _drive(torque_limit_nm=0.5) as d:
        assert d.apply(2.0, -7.0) == (0.5, -0.5)
        assert d.apply(0.5, -0.5) == (0.5, -0.5)  # at the limit: not clamped
        assert d.sent[-2:] == [(0.5, -0.5), (0.5, -0.5)]
        assert d.stats["clamped"] == 1 and d.stats["commands"] == 2


@pytest.mark.parametrize(
    "left, right", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 0.1), ("fast", 0.0), (None, 0)]
)
def test_non_finite_or_non_numbers_are_refused_and_change_nothing(
    left: object, right: object
) -> None:
    with _drive() as d:
        d.apply(0.2, 0.2)
        before = list(d.calls)
        with pytest.raises(InvalidCommandError):
            d.apply(left, right)  # type: ignore[arg-type]
        assert d.calls == before and d.applied == (0.2, 0.2)
        assert d.stats["rejected_nonfinite"] == 1 and d.stats["commands"] == 1


def test_apply_accepts_numbers_of_any_numeric_type() -> None:
    import numpy as np

    with _drive() as d:
        out = d.apply(np.float32(0.25), 1)  # type: ignore[arg-type]
        assert out == (0.25, 0.6) and all(type(x) is float for x in out)


@pytest.mark.parametrize("action", ["idle", "hold"])
def test_a_command_older_than_the_timeout_stops_the_wheels(action: str) -> None:
    d = _drive(command_timeout_s=0.2, timeout_action=action)
    clock = d.clock
    assert isinstance(clock, ManualClock)
    with d:
        d.apply(0.4, 0.4)
        clock.advance(0.15)
        d.poll()
        assert d.applied == (0.4, 0.4) and d.command_age_s == pytest.approx(0.15)
        clock.advance(0.1)
        d.poll()
        assert d.applied == (0.0, 0.0) and d.sent[-1] == (0.0, 0.0)
        assert d.stats["timeouts"] == 1 and d.command_age_s is None
        assert d.state().engaged is (action == "hold")
        assert d.health is DriveHealth.READY  # a timeout is not a fault
        clock.advance(1.0)
        d.poll()
        assert d.stats["timeouts"] == 1  # counted once, not every poll
        d.apply(0.1, 0.1)  # the next command drives again
        assert d.state().engaged and d.applied == (0.1, 0.1)


def test_expire_command_times_out_now_and_only_with_a_command_pending() -> None:
    with _drive(timeout_action="idle") as d:
        d.expire_command()
        assert d.stats["timeouts"] == 0
        d.apply(0.3, 0.3)
        d.expire_command()
        assert d.stats["timeouts"] == 1 and d.applied == (0.0, 0.0)
        assert not d.state().engaged


def test_stop_zeroes_and_idles_and_the_next_apply_re_engages() -> None:
    with _drive() as d:
        d.apply(0.3, 0.3)
        d.stop()
        assert d.applied == (0.0, 0.0) and not d.state().engaged and d.command_age_s is None
        d.apply(0.1, 0.0)
        assert d.calls[-2:] == [("engage", True), ("apply", 0.1, 0.0)]


def test_a_fault_refuses_torque_until_rearm() -> None:
    with _drive() as d:
        d.apply(0.3, 0.3)
        d.fault("over temperature")
        d.fault("over temperature")  # the same fault again is not a second one
        assert d.health is DriveHealth.FAULT and d.fault_reason == "over temperature"
        assert d.stats["faults"] == 1
        assert d.applied == (0.0, 0.0) and not d.state().engaged
        with pytest.raises(DriveFaultError, match="over temperature"):
            d.apply(0.1, 0.1)
        assert d.stats["rejected_fault"] == 1 and d.sent[-1] == (0.0, 0.0)
        st = d.state()
        assert st.health is DriveHealth.FAULT and st.fault == "over temperature"
        d.rearm()
        assert ("clear",) in d.calls
        assert d.health is DriveHealth.READY and d.fault_reason == ""
        assert d.apply(0.1, 0.1) == (0.1, 0.1)


def test_poll_faults_on_what_the_backend_reports() -> None:
    with _drive() as d:
        d.apply(0.2, 0.2)
        d.health_fault = "encoder lost"
        d.poll()
        assert d.health is DriveHealth.FAULT and d.fault_reason == "encoder lost"
        d.rearm()  # the fake clears its error
        d.poll()
        assert d.health is DriveHealth.READY


def test_the_watchdog_thread_times_out_a_silent_commander() -> None:
    d = FakeDrive(
        DriveConfig(command_timeout_s=0.05, watchdog_period_s=0.005), clock=time.monotonic
    )
    with d:
        d.apply(0.3, 0.3)
        assert wait_until(lambda: d.stats["timeouts"] == 1, 5.0)
        assert d.applied == (0.0, 0.0)
    assert d.health is DriveHealth.STOPPED


def test_the_watchdog_outlives_a_failing_backend_and_faults_the_drive() -> None:
    d = FakeDrive(DriveConfig(watchdog_period_s=0.005), clock=time.monotonic)
    with d:
        d.raise_in_health = True
        assert wait_until(lambda: d.health is DriveHealth.FAULT, 5.0)
        assert d.fault_reason == "watchdog poll failed"
        d.raise_in_health = False
        d.rearm()
        d.apply(0.1, 0.1)
        time.sleep(0.05)  # the thread still runs and the drive stays healthy
        assert d.health is DriveHealth.READY


def test_close_zeroes_idles_then_releases_and_is_idempotent() -> None:
    d = _drive()
    d.connect()
    d.apply(0.3, -0.3)
    d.close()
    assert d.calls[-3:] == [("apply", 0.0, 0.0), ("engage", False), ("close",)]
    assert d.health is DriveHealth.STOPPED and not d.is_connected
    d.close()
    assert d.calls.count(("close",)) == 1
    with pytest.raises(NotConnectedError):
        d.apply(0.0, 0.0)


def test_state_reports_the_backend_wheels_and_bus() -> None:
    with _drive() as d:
        d.apply(0.2, -0.1)
        clock = d.clock
        assert isinstance(clock, ManualClock)
        clock.advance(0.5)
        d.bus = "error-passive"
        st = d.state()
        assert st.left.velocity_rad_s == pytest.approx(2.0)
        assert st.left.angle_rad == pytest.approx(1.0)
        assert st.right.angle_rad == pytest.approx(-0.5)
        assert st.bus == "error-passive" and st.stamp_ns > 0
        st.stats["commands"] = 99  # a copy: the drive's counters are its own
        assert d.stats["commands"] == 1


def test_wheel_drive_is_abstract() -> None:
    with pytest.raises(TypeError):
        WheelDrive()  # type: ignore[abstract]
