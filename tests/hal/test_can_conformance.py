"""CANSimple 0.6 conformance of the drive against the emulated ODrive: firmware check,
procedure result and disarm reason in every start-up failure, telemetry, Set_Limits,
the ODrive's own watchdog through SDO, and the stop latency with the shipped defaults."""

from __future__ import annotations

import json
import threading
import time

import can
import pytest
from can.interfaces.virtual import VirtualBus

from hal.can import protocol as p
from hal.can.drive import CanDriveConfig, CanWheelDrive
from hal.can.emulator import EmulatedODrive
from hal.drive import DriveConfig
from hal.errors import ConfigError, DriveTimeoutError
from tests.hal.conftest import wait_for


def _cc(channel: str, **kw) -> CanDriveConfig:
    base = {
        "interface": "virtual",
        "channel": channel,
        "heartbeat_period_s": 0.05,
        "startup_timeout_s": 0.5,
    }
    return CanDriveConfig(**{**base, **kw})


def test_firmware_0_5_6_is_refused_with_one_line(channel):
    with EmulatedODrive(channel, (0, 1), heartbeat_period_s=0.05, firmware=(0, 5, 6)):
        drive = CanWheelDrive(_cc(channel), DriveConfig())
        with pytest.raises(p.FirmwareError) as err:
            drive.connect()
    msg = str(err.value)
    assert "\n" not in msg and not drive.is_connected
    assert msg.startswith("left wheel (node 0): no Get_Version answer in 0.5 s")
    assert "firmware before 0.6 has none" in msg and "0.6.x only" in msg
    assert "right wheel (node 1)" in msg


def test_a_firmware_that_answers_but_is_not_0_6_is_named(channel):
    with EmulatedODrive(channel, (0, 1), heartbeat_period_s=0.05, firmware=(0, 7, 1)) as emu:
        drive = CanWheelDrive(_cc(channel), DriveConfig())
        with pytest.raises(p.FirmwareError, match=r"firmware 0\.7\.1 \(hardware 4\.4\.58\) found"):
            drive.connect()
        # refused before anything that moves: no closed loop was asked for
        assert not emu.commands("Set_Axis_State")


def test_a_refused_closed_loop_names_procedure_result_and_disarm_reason(channel):
    with EmulatedODrive(channel, (0, 1), heartbeat_period_s=0.05) as emu:
        emu.refuse_closed_loop(1, p.ProcedureResult.NOT_CALIBRATED, p.ODriveError.CALIBRATION_ERROR)
        drive = CanWheelDrive(_cc(channel), DriveConfig())
        with pytest.raises(DriveTimeoutError) as err:
            drive.connect()
    assert str(err.value) == (
        "right wheel (node 1) refused closed loop: state IDLE, procedure result "
        "NOT_CALIBRATED, disarm reason CALIBRATION_ERROR (0x40000000)"
    )


def test_a_failed_calibration_reports_its_procedure_result(channel):
    with (
        EmulatedODrive(channel, (0, 1), heartbeat_period_s=0.05, calibration_s=0.1) as emu,
        CanWheelDrive(_cc(channel), DriveConfig()) as drive,
    ):
        drive.stop()
        emu.fail_calibration(0, p.ProcedureResult.PHASE_RESISTANCE_OUT_OF_RANGE)
        results = drive.calibrate(2.0)
    assert results == [
        "PHASE_RESISTANCE_OUT_OF_RANGE, disarm reason CALIBRATION_ERROR (0x40000000)",
        "SUCCESS",
    ]


def test_telemetry_and_limits(channel):
    with EmulatedODrive(channel, (0, 1), heartbeat_period_s=0.05) as emu:
        emu.set_telemetry(0, bus_voltage_v=22.5, fet_temp_c=44.0, motor_temp_c=61.5)
        cc = _cc(channel, telemetry_period_s=0.05, velocity_limit_rev_s=15.0, current_limit_a=7.5)
        with CanWheelDrive(cc, DriveConfig()) as drive:
            assert (emu.axis(0).velocity_limit, emu.axis(1).current_limit) == (15.0, 7.5)
            for _ in range(20):
                drive.apply(0.3, 0.3)
                time.sleep(0.01)
                if drive.state().left.torque_estimate_nm:
                    break
            assert wait_for(lambda: drive.state().left.bus_voltage_v == 22.5)
            left = drive.state().left
            assert (left.fet_temp_c, left.motor_temp_c) == (44.0, 61.5)
            assert left.bus_current_a == pytest.approx(0.1)
            assert wait_for(lambda: drive.state().left.torque_estimate_nm == pytest.approx(0.3))


class HangableBus(VirtualBus):
    """A virtual bus that can "hang": after :attr:`hang` is set nothing more leaves,
    as when the robot computer freezes with the hal process in it."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.hang = threading.Event()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self.hang.is_set():
            super().send(msg, timeout)


def test_the_odrive_watchdog_is_set_through_sdo_and_stops_a_hung_host(channel, tmp_path):
    ep = tmp_path / "flat_endpoints.json"
    buses: list[HangableBus] = []

    def factory() -> can.BusABC:
        buses.append(HangableBus(channel=channel, receive_own_messages=False))
        return buses[-1]

    # watchdog_timeout_s=0: the emulated ODrive's watchdog starts off, as on a fresh ODrive
    with EmulatedODrive(channel, (0, 1), heartbeat_period_s=0.05, watchdog_timeout_s=0) as emu:
        assert not emu.axis(0).watchdog_on
        ep.write_text(json.dumps(emu.flat_endpoints()))
        cc = _cc(channel, flat_endpoints=str(ep), odrive_watchdog_s=0.2)
        drive = CanWheelDrive(cc, DriveConfig(command_timeout_s=5.0), bus_factory=factory)
        with drive:
            a = emu.axis(1)
            assert a.watchdog_on and a.watchdog_s == pytest.approx(0.2)
            drive.apply(0.3, 0.3)
            assert wait_for(lambda: emu.axis(0).input_torque == pytest.approx(0.3))
            drive.stop()  # idle: the drive goes on feeding the ODrive's watchdog
            t_idle = time.monotonic()
            time.sleep(0.5)
            feeds = [e for e in emu.commands("Set_Input_Torque") if e[0] > t_idle + 0.05]
            assert len(feeds) >= 2 * 5 and all(e[3] == 0.0 for e in feeds)  # 2 axes, 50 ms
            assert emu.axis(0).error == 0
            drive.apply(0.3, 0.3)
            assert wait_for(lambda: emu.axis(0).input_torque == pytest.approx(0.3))
            buses[-1].hang.set()  # the host freezes; its own timeout (5 s) is far away
            assert wait_for(lambda: emu.axis(0).state == p.AxisState.IDLE, 1.0)
            assert emu.axis(0).error & p.ODriveError.WATCHDOG_TIMER_EXPIRED
            assert emu.plant.torque == [0.0, 0.0]
            buses[-1].hang.clear()


def test_flat_endpoints_of_another_firmware_are_refused(channel, tmp_path):
    ep = tmp_path / "flat_endpoints.json"
    with EmulatedODrive(channel, (0, 1), heartbeat_period_s=0.05) as emu:
        doc = emu.flat_endpoints()
        doc["fw_version"] = "0.6.8"
        ep.write_text(json.dumps(doc))
        drive = CanWheelDrive(_cc(channel, flat_endpoints=str(ep)), DriveConfig())
        with pytest.raises(ConfigError, match="is for firmware 0.6.8, the ODrives run 0.6.10"):
            drive.connect()


def test_zero_torque_within_200_ms_with_the_shipped_defaults(channel):
    """The shipped command_timeout_s 0.2: the zero frame is on the bus within 200 ms
    of the last command (from the frame's bus timestamp)."""
    dc = DriveConfig()
    assert dc.command_timeout_s == 0.2
    sniff = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    late = []
    with EmulatedODrive(channel, (0, 1)), CanWheelDrive(_cc(channel), dc) as drive, sniff:
        for _ in range(5):
            while sniff.recv(0) is not None:
                pass
            t_cmd = time.time()  # the virtual bus stamps each frame with time.time()
            drive.apply(0.3, 0.3)
            t_zero = None
            while time.time() - t_cmd < 0.5:
                m = sniff.recv(0.05)
                if m is not None and m.arbitration_id == 0x00E and bytes(m.data) == bytes(8):
                    t_zero = m.timestamp  # when it was sent, not when we got round to it
                    break
            assert t_zero is not None
            late.append(t_zero - t_cmd)
            time.sleep(0.05)
    assert max(late) < 0.200, [f"{1e3 * x:.1f} ms" for x in late]
    assert min(late) > 0.15  # and not much earlier either
