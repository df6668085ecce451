"""The CAN wheel drive against the emulated ODrive on python-can's virtual bus."""

from __future__ import annotations

import errno
import math
import time

import can
import pytest

from hal.can import protocol as p
from hal.can.drive import CanDriveConfig, CanWheelDrive
from hal.drive import DriveConfig, DriveHealth
from hal.errors import (
    ConfigError,
    DriveError,
    DriveFaultError,
    DriveTimeoutError,
    InvalidCommandError,
)
from tests.hal.conftest import make_drive, wait_for

#: command ids the ODrive sends (answers to requests included)
ODRIVE_SENDS = {p.GET_VERSION, p.GET_ERROR, p.TXSDO, *p.FLOAT_PAIRS}


def _frames(sniffer, cmd=None):
    """Host -> ODrive data frames (no requests, no answers) as (id, payload)."""
    return [
        (m.arbitration_id, bytes(m.data))
        for _, m in sniffer.sent_by_host(cmd)
        if not m.is_remote_frame and (m.arbitration_id & 0x1F) not in ODRIVE_SENDS
    ]


def test_startup_sends_clear_mode_zero_closed_loop_in_that_order(channel, emulator, sniffer):
    with make_drive(channel) as drive:
        assert drive.health is DriveHealth.READY and drive.state().engaged
        assert emulator.axis(0).state == p.AxisState.CLOSED_LOOP_CONTROL
        assert emulator.axis(1).control_mode == p.ControlMode.TORQUE_CONTROL
        first = _frames(sniffer)[:8]
    # Hand-written from the 0.6 table: node 0 ids 0x000.., node 1 ids 0x020..
    assert first == [
        (0x018, bytes.fromhex("00")),
        (0x038, bytes.fromhex("00")),
        (0x00B, bytes.fromhex("01000000 01000000")),
        (0x02B, bytes.fromhex("01000000 01000000")),
        (0x00E, bytes(8)),
        (0x02E, bytes(8)),
        (0x007, bytes.fromhex("08000000 00000000")),
        (0x027, bytes.fromhex("08000000 00000000")),
    ]


def test_shutdown_sends_zero_torque_then_idle(channel, emulator, sniffer):
    drive = make_drive(channel)
    drive.connect()
    drive.apply(0.3, 0.3)
    time.sleep(0.05)
    n = len(_frames(sniffer))
    drive.close()
    assert wait_for(lambda: len(_frames(sniffer)) >= n + 4)
    tail = _frames(sniffer)[n:]
    zero_at = tail.index((0x00E, bytes(8)))
    idle_at = tail.index((0x007, bytes.fromhex("01000000 00000000")))
    assert zero_at < idle_at and (0x027, bytes.fromhex("01000000 00000000")) in tail[idle_at:]
    assert emulator.axis(0).state == p.AxisState.IDLE and emulator.axis(1).state == p.AxisState.IDLE
    assert drive.health is DriveHealth.STOPPED


def test_torques_reach_the_drive_with_direction_and_gear(channel, emulator, sniffer):
    cc = CanDriveConfig(
        interface="virtual",
        channel=channel,
        heartbeat_period_s=0.05,
        gear_ratio=2.0,
        direction=(1, -1),
    )
    with CanWheelDrive(cc, DriveConfig(torque_limit_nm=0.6)) as drive:
        applied = drive.apply(1.0, 0.5)  # left clamped to 0.6
        assert applied == (0.6, 0.5)
        # motor torque = direction * wheel / gear: 0.3 and -0.25
        assert wait_for(lambda: (0x02E, bytes.fromhex("000080BE 00000000")) in _frames(sniffer))
        assert wait_for(lambda: math.isclose(emulator.axis(0).input_torque, 0.3, rel_tol=1e-6))
        assert emulator.axis(1).input_torque == -0.25
        assert drive.stats["clamped"] == 1


def test_encoder_estimates_become_wheel_state(channel, emulator):
    cc = CanDriveConfig(
        interface="virtual",
        channel=channel,
        heartbeat_period_s=0.05,
        gear_ratio=2.0,
        direction=(1, -1),
    )
    with CanWheelDrive(cc, DriveConfig()) as drive:
        for _ in range(15):  # both wheels forward
            drive.apply(0.2, 0.2)
            time.sleep(0.01)
        time.sleep(0.03)
        st = drive.state()
        pos0, vel0 = emulator.plant.estimate(0)
        pos1, vel1 = emulator.plant.estimate(1)
    # Forward on both wheels although motor 1 turns the other way (direction -1).
    assert st.left.velocity_rad_s > 1.0 and st.right.velocity_rad_s > 1.0
    assert vel1 < 0 < vel0
    # wheel angle = direction * 2 pi * motor rev / gear, within an encoder period of drift
    assert st.left.angle_rad == pytest.approx(pos0 * math.pi, rel=0.2)
    assert st.right.angle_rad == pytest.approx(-pos1 * math.pi, rel=0.2)
    assert st.left.torque_nm == 0.2 and st.bus == "ok"


def test_command_timeout_zeroes_torque_within_200_ms(channel, emulator, sniffer):
    with make_drive(channel, command_timeout_s=0.1) as drive:  # 100 ms of margin
        for _ in range(10):
            drive.apply(0.4, 0.4)
            time.sleep(0.01)
        last = time.monotonic()
        assert wait_for(lambda: not drive.state().engaged, 0.5)

        def after(cmd, data):
            return [t for t, m in sniffer.sent_by_host(cmd) if t > last and bytes(m.data) == data]

        # the frames are on their way when the drive says so; give them time to arrive
        assert wait_for(lambda: after(p.SET_AXIS_STATE, bytes.fromhex("01000000 00000000")), 0.5)
        zeros = after(p.SET_INPUT_TORQUE, bytes(8))
        idles = after(p.SET_AXIS_STATE, bytes.fromhex("01000000 00000000"))
        assert zeros and idles
        assert zeros[0] - last < 0.200, f"zero torque came {1e3 * (zeros[0] - last):.0f} ms late"
        assert zeros[0] <= idles[0]
        assert drive.stats["timeouts"] == 1 and drive.health is DriveHealth.READY
        drive.apply(0.1, 0.1)  # the next command re-engages
        assert wait_for(lambda: emulator.axis(0).state == p.AxisState.CLOSED_LOOP_CONTROL)


def test_hold_timeout_keeps_closed_loop_with_zero_torque(channel, emulator):
    with make_drive(channel, command_timeout_s=0.05, timeout_action="hold") as drive:
        drive.apply(0.4, 0.4)
        assert wait_for(lambda: drive.stats["timeouts"] == 1, 0.5)
        time.sleep(0.6)  # longer than the emulator's 0.5 s watchdog: zero setpoints feed it
        assert emulator.axis(0).state == p.AxisState.CLOSED_LOOP_CONTROL
        assert emulator.axis(0).input_torque == 0.0 and emulator.axis(0).error == 0
        assert drive.state().engaged and drive.health is DriveHealth.READY


def test_heartbeat_loss_stops_both_wheels_and_is_reported(channel, emulator):
    with make_drive(channel) as drive:
        drive.apply(0.3, 0.3)
        emulator.set_silent(1)
        t0 = time.monotonic()
        assert wait_for(lambda: drive.health is DriveHealth.FAULT, 1.0)
        # 3 heartbeat periods of 50 ms, plus the period that was under way
        assert time.monotonic() - t0 < 0.3
        st = drive.state()
        assert "no heartbeat from right wheel (node 1)" in st.fault and not st.engaged
        assert wait_for(lambda: emulator.axis(0).state == p.AxisState.IDLE)
        assert emulator.axis(0).input_torque == 0.0
        with pytest.raises(DriveFaultError, match="no heartbeat"):
            drive.apply(0.1, 0.1)
        emulator.set_silent(1, False)
        drive.rearm()
        assert drive.health is DriveHealth.READY
        drive.apply(0.1, 0.1)
        assert wait_for(lambda: emulator.axis(1).state == p.AxisState.CLOSED_LOOP_CONTROL)


def test_axis_error_stops_both_wheels_with_decoded_reason(channel, emulator, caplog):
    with make_drive(channel) as drive:
        drive.apply(0.3, 0.3)
        emulator.inject_error(0, p.ODriveError.DRV_FAULT | p.ODriveError.MOTOR_OVER_TEMP)
        assert wait_for(lambda: drive.health is DriveHealth.FAULT, 0.5)
        # named with the heartbeat's procedure result and Get_Error's disarm reason
        assert drive.fault_reason == (
            "left wheel (node 0) axis error DRV_FAULT|MOTOR_OVER_TEMP (0x00002020): "
            "state IDLE, procedure result SUCCESS, disarm reason "
            "DRV_FAULT|MOTOR_OVER_TEMP (0x00002020)"
        )
        assert "DRV_FAULT|MOTOR_OVER_TEMP" in caplog.text
        assert wait_for(lambda: emulator.axis(1).state == p.AxisState.IDLE)  # the healthy one too
        # rearm sends Clear_Errors; the emulated ODrive clears and the drive is READY again
        drive.rearm()
        assert emulator.axis(0).error == 0 and drive.health is DriveHealth.READY
        drive.apply(0.2, 0.2)
        assert wait_for(lambda: emulator.axis(0).input_torque == pytest.approx(0.2))


def test_rearm_with_a_persisting_error_faults_again(channel, emulator):
    with make_drive(channel) as drive:
        emulator.inject_error(1, p.ODriveError.DC_BUS_UNDER_VOLTAGE)
        assert wait_for(lambda: drive.health is DriveHealth.FAULT, 0.5)
        drive.rearm()
        emulator.inject_error(1, p.ODriveError.DC_BUS_UNDER_VOLTAGE)  # comes straight back
        assert wait_for(lambda: drive.health is DriveHealth.FAULT, 0.5)
        assert "DC_BUS_UNDER_VOLTAGE" in drive.fault_reason


def test_garbage_frames_are_counted_not_fatal(channel, emulator):
    with make_drive(channel) as drive:
        emulator.send_garbage(40)
        assert wait_for(lambda: drive.stats["rx_garbage"] >= 20)
        assert drive.stats["rx_foreign"] >= 10  # the extended-id aliases
        drive.apply(0.1, 0.1)
        time.sleep(0.1)
        assert drive.health is DriveHealth.READY and drive.state().bus == "ok"
        assert emulator.axis(0).input_torque == pytest.approx(0.1)


def test_nan_is_rejected_and_nothing_is_sent(channel, emulator, sniffer):
    with make_drive(channel) as drive:
        drive.apply(0.2, 0.2)
        with pytest.raises(InvalidCommandError):
            drive.apply(math.nan, 0.0)
        with pytest.raises(InvalidCommandError):
            drive.apply(0.0, math.inf)
        time.sleep(0.05)
        torques = {bytes(m.data) for _, m in sniffer.sent_by_host(p.SET_INPUT_TORQUE)}
        assert torques <= {
            bytes(8),
            bytes.fromhex("CDCC4C3E 00000000"),
            bytes.fromhex("CDCC4CBE 00000000"),
        }
        assert drive.applied == (0.2, 0.2)


def test_estop_latches_on_the_odrive_and_rearm_clears_it(channel, emulator):
    with make_drive(channel) as drive:
        drive.estop()
        assert drive.health is DriveHealth.FAULT
        assert wait_for(lambda: emulator.axis(1).error & p.ODriveError.ESTOP_REQUESTED)
        drive.rearm()
        assert drive.health is DriveHealth.READY and emulator.axis(1).error == 0


def test_startup_without_odrive_times_out_clearly(channel):
    cc = CanDriveConfig(interface="virtual", channel=channel, startup_timeout_s=0.2)
    drive = CanWheelDrive(cc, DriveConfig())
    with pytest.raises(DriveTimeoutError, match="no heartbeat at start-up from left wheel"):
        drive.connect()
    assert not drive.is_connected


def test_startup_without_encoder_estimates_says_what_to_set(channel):
    from hal.can.emulator import EmulatedODrive

    with EmulatedODrive(channel, (0, 1), heartbeat_period_s=0.05, encoder_period_s=60.0) as emu:
        cc = CanDriveConfig(
            interface="virtual", channel=channel, heartbeat_period_s=0.05, encoder_timeout_s=0.3
        )
        drive = CanWheelDrive(cc, DriveConfig())
        try:
            with pytest.raises(DriveTimeoutError, match="encoder_msg_rate_ms"):
                drive.connect()
        finally:
            drive.close()
        assert emu.axis(0).state == p.AxisState.IDLE  # never engaged


def test_a_bus_that_cannot_open_is_a_drive_error():
    cc = CanDriveConfig(interface="socketcan", channel="nosuchcan9")
    with pytest.raises(DriveError, match="cannot open CAN bus socketcan/nosuchcan9"):
        CanWheelDrive(cc, DriveConfig()).connect()


def test_bad_can_settings_are_config_errors():
    with pytest.raises(ConfigError, match="node_ids"):
        CanDriveConfig(node_ids=(1, 1))
    with pytest.raises(ConfigError, match="direction"):
        CanDriveConfig(direction=(1, 0))
    with pytest.raises(ConfigError, match="gear_ratio"):
        CanDriveConfig(gear_ratio=-2)


class FlakyBus(can.BusABC):
    """A virtual bus whose sends and receives can be made to fail."""

    def __init__(self, channel: str, *, enobufs: int = 0, recv_error: bool = False) -> None:
        self._inner = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.enobufs = enobufs
        self.recv_error = recv_error
        super().__init__(channel=channel)

    def send(self, msg, timeout=None):
        if self.enobufs > 0:
            self.enobufs -= 1
            raise can.CanOperationError("No buffer space available", error_code=errno.ENOBUFS)
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        if self.recv_error:
            raise can.CanOperationError("Network is down", error_code=errno.ENETDOWN)
        return self._inner.recv(timeout), False

    def shutdown(self):
        self._inner.shutdown()
        super().shutdown()


def test_full_transmit_queue_is_retried_then_counted(channel, emulator):
    buses: list[FlakyBus] = []

    def factory():
        buses.append(FlakyBus(channel))
        return buses[-1]

    cc = CanDriveConfig(
        interface="virtual", channel=channel, heartbeat_period_s=0.05, tx_retry_s=0.05
    )
    with CanWheelDrive(cc, DriveConfig(), bus_factory=factory) as drive:
        buses[0].enobufs = 3  # a short burst: retried, then sent
        drive.apply(0.25, 0.25)
        assert wait_for(lambda: emulator.axis(0).input_torque == 0.25)
        assert drive.stats["tx_retries"] >= 3 and drive.stats["tx_dropped"] == 0
        buses[0].enobufs = 10**9  # a queue that stays full: frames dropped, never fatal
        drive.apply(0.1, 0.1)
        assert wait_for(lambda: drive.stats["tx_dropped"] >= 2)
        buses[0].enobufs = 0
        drive.apply(0.15, 0.15)
        assert wait_for(lambda: emulator.axis(0).input_torque == pytest.approx(0.15))
        assert drive.health is DriveHealth.READY and drive.state().bus == "ok"


def test_bus_error_is_reported_faults_and_the_bus_is_reopened(channel, emulator):
    buses: list[FlakyBus] = []

    def factory():
        buses.append(FlakyBus(channel))
        return buses[-1]

    cc = CanDriveConfig(
        interface="virtual", channel=channel, heartbeat_period_s=0.05, reopen_backoff_s=0.05
    )
    with CanWheelDrive(cc, DriveConfig(), bus_factory=factory) as drive:
        drive.apply(0.2, 0.2)
        buses[0].recv_error = True
        assert wait_for(lambda: drive.health is DriveHealth.FAULT, 0.5)
        assert "CAN bus error: receive failed: Network is down" in drive.fault_reason
        seen = set()
        assert wait_for(lambda: seen.add(drive.state().bus) or drive.stats["bus_reopens"] == 1, 1.0)
        assert any(s.startswith(("error:", "reopening")) for s in seen)
        assert wait_for(lambda: drive.state().bus == "ok")
        # the stop is repeated on the new bus: both axes idle with zero torque
        assert wait_for(lambda: emulator.axis(0).state == p.AxisState.IDLE)
        drive.rearm()
        drive.apply(0.1, 0.1)
        assert wait_for(lambda: emulator.axis(1).input_torque == pytest.approx(-0.1))
        assert drive.health is DriveHealth.READY and len(buses) == 2


def test_a_dead_receive_thread_is_noticed_and_restarted(channel, emulator):
    with make_drive(channel) as drive:
        real = drive._on_frame
        calls = {"n": 0}

        def crash_once(msg):
            calls["n"] += 1
            if calls["n"] == 1:
                raise RuntimeError("decoder bug")
            real(msg)

        drive._on_frame = crash_once  # the next frame kills the rx thread
        assert wait_for(lambda: drive.health is DriveHealth.FAULT, 0.5)
        assert drive.fault_reason == "CAN bus error: receive thread died: decoder bug"
        assert wait_for(lambda: drive.stats["bus_reopens"] == 1 and drive.state().bus == "ok", 1.0)
        drive.rearm()
        assert drive.health is DriveHealth.READY
