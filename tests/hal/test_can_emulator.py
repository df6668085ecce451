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
