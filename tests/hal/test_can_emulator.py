"""The emulated ODrive itself, driven with raw frames from another bus."""

from __future__ import annotations

import struct
import time

import can
import pytest

from hal.can import protocol as p
from hal.can.emulator import EmulatedODrive, MotorPlant
from hal.errors import ConfigError
from tests.hal.conftest import wait_for


def _host(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)


def _recv(bus: can.BusABC, arb: int, timeout: float = 0.5) -> can.Message | None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = bus.recv(timeout=0.05)
        if m is not None and m.arbitration_id == arb:
            return m
    return None


def test_heartbeat_and_encoder_rates(channel):
    with (
        EmulatedODrive(channel, (2, 5), heartbeat_period_s=0.05, encoder_period_s=0.01),
        _host(channel) as bus,
    ):
        t0 = time.monotonic()
        got: dict[int, int] = {}
        while time.monotonic() - t0 < 0.5:
            m = bus.recv(timeout=0.05)
            if m is not None:
                got[m.arbitration_id] = got.get(m.arbitration_id, 0) + 1
    # node 2: ids 0x41 heartbeat, 0x49 encoder; node 5: 0xA1, 0xA9
    assert 7 <= got[0x041] <= 12 and 7 <= got[0x0A1] <= 12  # ~20 Hz for 0.5 s
    assert 30 <= got[0x049] <= 55 and 30 <= got[0x0A9] <= 55  # ~100 Hz, tick-limited


def test_torque_acts_only_in_closed_loop_torque_mode(channel):
    with EmulatedODrive(channel, (0, 1)) as emu, _host(channel) as bus:
        bus.send(p.encode_set_input_torque(0, 0.2))
        bus.send(p.encode_set_axis_state(0, 8))  # closed loop, but still position mode
        assert wait_for(lambda: emu.axis(0).state == p.AxisState.CLOSED_LOOP_CONTROL)
        time.sleep(0.05)
        assert emu.plant.estimate(0)[1] == 0.0
        bus.send(p.encode_set_controller_mode(0, 1, 1))
        assert wait_for(lambda: emu.plant.estimate(0)[1] > 0.5)
        assert emu.plant.estimate(1) == (0.0, 0.0)  # the other axis never moved


def test_watchdog_latches_an_error_and_idles(channel):
    with EmulatedODrive(channel, (0, 1), watchdog_timeout_s=0.1) as emu, _host(channel) as bus:
        bus.send(p.encode_set_controller_mode(1, 1, 1))
        bus.send(p.encode_set_axis_state(1, 8))
        bus.send(p.encode_set_input_torque(1, 0.1))
        assert wait_for(lambda: emu.axis(1).state == p.AxisState.CLOSED_LOOP_CONTROL)
        # the host goes quiet
        assert wait_for(lambda: emu.axis(1).state == p.AxisState.IDLE, 0.5)
        assert emu.axis(1).error == p.ODriveError.WATCHDOG_TIMER_EXPIRED
        while bus.recv(timeout=0) is not None:  # drop heartbeats from before the trip
            pass
        hb = p.decode_heartbeat(_recv(bus, 0x021).data)
        assert hb.axis_error == 0x01000000 and hb.axis_state == 1
        # closed loop is refused while the error is latched; Clear_Errors lifts it
        bus.send(p.encode_set_axis_state(1, 8))
        time.sleep(0.05)
        assert emu.axis(1).state == p.AxisState.IDLE
        bus.send(p.encode_clear_errors(1))
        bus.send(p.encode_set_axis_state(1, 8))
        assert wait_for(lambda: emu.axis(1).state == p.AxisState.CLOSED_LOOP_CONTROL)


def test_encoder_estimates_on_request(channel):
    with EmulatedODrive(channel, (3,), encoder_period_s=10.0) as emu, _host(channel) as bus:
        emu.plant.pos_rev[0] = 1.5
        time.sleep(0.02)
        bus.send(
            can.Message(arbitration_id=0x069, is_remote_frame=True, dlc=8, is_extended_id=False)
        )
        m = _recv(bus, 0x069)
        assert m is not None and struct.unpack("<ff", m.data) == (1.5, 0.0)


def test_malformed_commands_are_counted(channel):
    with EmulatedODrive(channel, (0, 1)) as emu, _host(channel) as bus:
        bus.send(can.Message(arbitration_id=0x00E, data=b"\x00\x00", is_extended_id=False))
        bus.send(can.Message(arbitration_id=0x007, data=b"", is_extended_id=False))
        assert wait_for(lambda: emu.rx_malformed == 2)
        assert emu.axis(0).state == p.AxisState.IDLE


def test_motor_plant_reaches_its_terminal_speed():
    plant = MotorPlant(1, inertia_kgm2=1e-3, damping_nms=1e-2)
    plant.set_torque(0, 0.1)
    for _ in range(5000):
        plant.step(0.001)
    # terminal w = tau / b = 10 rad/s = 1.59 rev/s
    assert plant.estimate(0)[1] == pytest.approx(10 / (2 * 3.141592653589793), rel=1e-3)
    with pytest.raises(ConfigError):
        MotorPlant(1, inertia_kgm2=0)


def _ask(bus: can.BusABC, node: int, cmd: int) -> can.Message | None:
    bus.send(p.encode_request(node, cmd))
    return _recv(bus, p.arbitration_id(node, cmd))


def test_requests_are_answered_as_0_6_does(channel):
    with EmulatedODrive(channel, (0, 1)) as emu, _host(channel) as bus:
        v = _ask(bus, 1, p.GET_VERSION)
        assert v is not None and p.decode_version(v.data).fw == (0, 6, 10)
        emu.set_telemetry(1, fet_temp_c=40.0, bus_voltage_v=23.0)
        t = _ask(bus, 1, p.GET_TEMPERATURE)
        assert t is not None and p.decode_float_pair(p.GET_TEMPERATURE, t.data) == (40.0, 28.0)
        b = _ask(bus, 1, p.GET_BUS_VOLTAGE_CURRENT)
        assert b is not None and p.decode_float_pair(p.GET_BUS_VOLTAGE_CURRENT, b.data)[0] == 23.0
        emu.inject_error(1, p.ODriveError.DRV_FAULT)
        e = _ask(bus, 1, p.GET_ERROR)
        assert e is not None and p.decode_error(e.data) == (0x20, 0)  # was idle: no disarm
        bus.send(p.encode_set_limits(0, 12.0, 6.0))
        assert wait_for(lambda: emu.axis(0).current_limit == 6.0)


def test_a_0_5_6_emulator_does_not_answer_get_version(channel):
    with EmulatedODrive(channel, (0, 1), firmware=(0, 5, 6)), _host(channel) as bus:
        assert _recv(bus, 0x001) is not None  # alive: heartbeats
        assert _ask(bus, 0, p.GET_VERSION) is None


def test_sdo_reads_and_writes_the_watchdog(channel):
    with EmulatedODrive(channel, (0, 1), watchdog_timeout_s=0) as emu, _host(channel) as bus:
        ids = {k: v["id"] for k, v in emu.flat_endpoints()["endpoints"].items()}
        bus.send(p.encode_sdo_write(0, ids["axis0.config.watchdog_timeout"], "float", 0.25))
        bus.send(p.encode_sdo_write(0, ids["axis0.config.enable_watchdog"], "bool", True))
        assert wait_for(lambda: emu.axis(0).watchdog_on and emu.axis(0).watchdog_s == 0.25)
        bus.send(p.encode_sdo_read(0, ids["axis0.config.watchdog_timeout"]))
        m = _recv(bus, p.arbitration_id(0, p.TXSDO))
        assert m is not None
        ep, raw = p.decode_txsdo(m.data)
        assert ep == ids["axis0.config.watchdog_timeout"] and p.sdo_value("float", raw) == 0.25
        assert not emu.axis(1).watchdog_on  # the other axis untouched
