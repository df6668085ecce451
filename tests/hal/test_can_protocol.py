"""Golden bytes of every CANSimple frame, written by hand from the ODrive 0.6 message
table (id = node << 5 | cmd, little-endian, IEEE-754 floats), not from the encoder."""

from __future__ import annotations

import math

import pytest

from hal.can import protocol as p

# (frame, expected 11-bit id, expected payload)
GOLDEN = [
    # Estop 0x02, node 1: id 0x20 | 0x02, no payload
    (lambda: p.encode_estop(1), 0x022, ""),
    # Set_Axis_State 0x07 closed loop (8), node 1: 8 bytes as the DBC declares
    (lambda: p.encode_set_axis_state(1, 8), 0x027, "08 00 00 00 00 00 00 00"),
    # Set_Axis_State idle (1), node 0
    (lambda: p.encode_set_axis_state(0, 1), 0x007, "01 00 00 00 00 00 00 00"),
    # Set_Controller_Mode 0x0B torque (1), passthrough (1), node 0 and node 3
    (lambda: p.encode_set_controller_mode(0, 1, 1), 0x00B, "01 00 00 00 01 00 00 00"),
    (lambda: p.encode_set_controller_mode(3, 1, 1), 0x06B, "01 00 00 00 01 00 00 00"),
    # Set_Input_Torque 0x0E: 0.5 = 0x3F000000, -0.25 = 0xBE800000, 0 = 0
    (lambda: p.encode_set_input_torque(0, 0.5), 0x00E, "00 00 00 3F 00 00 00 00"),
    (lambda: p.encode_set_input_torque(1, -0.25), 0x02E, "00 00 80 BE 00 00 00 00"),
    (lambda: p.encode_set_input_torque(0x3F, 0.0), 0x7EE, "00 00 00 00 00 00 00 00"),
    # Clear_Errors 0x18, Identify = 0
    (lambda: p.encode_clear_errors(0), 0x018, "00"),
    (lambda: p.encode_clear_errors(1), 0x038, "00"),
    # Heartbeat 0x01 (what the emulator sends): error 0x01000020, closed loop, result 0,
    # trajectory done
    (
        lambda: p.encode_heartbeat(1, p.Heartbeat(0x01000020, 8, 0, True)),
        0x021,
        "20 00 00 01 08 00 01 00",
    ),
    # Get_Encoder_Estimates 0x09: pos 1.0 = 0x3F800000, vel -2.0 = 0xC0000000
    (lambda: p.encode_encoder_estimates(0, 1.0, -2.0), 0x009, "00 00 80 3F 00 00 00 C0"),
]


@pytest.mark.parametrize(("make", "arb", "data"), GOLDEN)
def test_frames_match_the_spec_byte_for_byte(make, arb, data) -> None:
    msg = make()
    assert msg.arbitration_id == arb
    assert not msg.is_extended_id and not msg.is_remote_frame
    assert bytes(msg.data) == bytes.fromhex(data)
    assert msg.dlc == len(bytes.fromhex(data))


def test_heartbeat_decodes_the_spec_layout() -> None:
    hb = p.decode_heartbeat(bytes.fromhex("20 00 00 01 08 03 00 00"))
    assert hb == p.Heartbeat(
        axis_error=0x01000020, axis_state=8, procedure_result=3, trajectory_done=False
    )
    assert p.split_id(0x021) == (1, p.HEARTBEAT)


def test_encoder_estimates_decode() -> None:
    assert p.decode_encoder_estimates(bytes.fromhex("00 00 80 3F 00 00 00 C0")) == (1.0, -2.0)


@pytest.mark.parametrize(
    ("decode", "data"),
    [
        (p.decode_heartbeat, "20 00 00"),
        (p.decode_heartbeat, ""),
        (p.decode_encoder_estimates, "00 00 80 3F 00 00 00"),
        (p.decode_set_axis_state, "08"),
        (p.decode_set_controller_mode, "01 00 00 00"),
        (p.decode_set_input_torque, "00 00"),
    ],
)
def test_short_frames_are_rejected_with_a_clear_error(decode, data: str) -> None:
    with pytest.raises(p.CanFrameError, match="needs"):
        decode(bytes.fromhex(data))


def test_nan_payloads_and_bad_ids_are_rejected() -> None:
    with pytest.raises(p.CanFrameError):
        p.decode_encoder_estimates(bytes.fromhex("00 00 C0 7F 00 00 00 00"))
    with pytest.raises(p.CanFrameError):
        p.encode_set_input_torque(0, math.nan)
    with pytest.raises(p.CanFrameError, match="node id"):
        p.encode_estop(64)


def test_error_bits_decode_to_names() -> None:
    assert p.describe_error(0) == "no error"
    assert p.describe_error(0x01000020) == "DRV_FAULT|WATCHDOG_TIMER_EXPIRED (0x01000020)"
    assert p.describe_error(0x02000000) == "ESTOP_REQUESTED (0x02000000)"
    # bit 20 is not named in 0.6
    assert p.error_names(0x00100001) == ["INITIALIZING", "BIT_20"]
    assert p.describe_state(8) == "CLOSED_LOOP_CONTROL"
    # named by later 0.6 firmware (odrive 0.6.11 enums), not the 0.6.10 DBC
    assert p.describe_error(0x00020000) == "REQUESTED_CURRENT_TOO_HIGH (0x00020000)"
    assert [p.describe_state(s) for s in (5, 15, 16)] == [
        "SENSORLESS_CONTROL",
        "HARMONIC_CALIBRATION",
        "HARMONIC_CALIBRATION_COMMUTATION",
    ]
    assert p.describe_result(3) == "DISARMED" and p.describe_result(99) == "procedure result 99"


def test_version_and_the_firmware_check() -> None:
    v = p.decode_version(bytes.fromhex("02 04 04 3A 00 06 0A 00"))
    assert v == p.Version(2, (4, 4, 58), (0, 6, 10), False)
    assert p.check_firmware(v) is None
    old = p.Version(2, (3, 6, 56), (0, 5, 6), False)
    assert p.check_firmware(old) == (
        "firmware 0.5.6 (hardware 3.6.56) found, but Strata speaks ODrive CANSimple "
        "of firmware 0.6.x only"
    )


def test_sdo_frames() -> None:
    # write watchdog_timeout (float) 0.5 to endpoint 200, node 1: opcode 1, id C8 00
    m = p.encode_sdo_write(1, 200, "float", 0.5)
    assert m.arbitration_id == 0x024 and bytes(m.data) == bytes.fromhex("01 C8 00 00 00 00 00 3F")
    m = p.encode_sdo_write(0, 201, "bool", True)
    assert bytes(m.data) == bytes.fromhex("01 C9 00 00 01 00 00 00")
    assert bytes(p.encode_sdo_read(0, 0x1234).data) == bytes.fromhex("00 34 12 00 00 00 00 00")
    ep, raw = p.decode_txsdo(bytes.fromhex("00 C8 00 00 00 00 00 3F"))
    assert ep == 200 and p.sdo_value("float", raw) == 0.5
    with pytest.raises(p.CanFrameError, match="SDO type"):
        p.encode_sdo_write(0, 1, "double", 1.0)
