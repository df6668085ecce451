"""ODrive CANSimple frames (firmware 0.6.x): encode, decode, and names.

Source of truth: ODrive's published DBC, shipped in :mod:`hal.can.dbc`
(``odrive-cansimple-0.6.10.dbc``). Every frame is a classic CAN data frame with an
11-bit identifier ``node_id << 5 | cmd_id`` (node 0..0x3F, command 0..0x1F); signals
are little-endian, floats IEEE-754 single precision, and every frame is as long as the
DBC declares it (8 bytes for all but Estop (0), Clear_Errors and Reboot (1)). The
codec is plain :mod:`struct` (it runs for every setpoint); CI decodes each frame it
makes with the DBC through cantools (``tests/hal/test_can_dbc.py``). State, error,
procedure-result and mode names are the DBC's value tables (:mod:`hal.can.dbc`).

Where 0.5.x differs: no Get_Version (0x000) and no Get_Error (0x003 was
Get_Motor_Error), the heartbeat's bytes 5..7 carried motor / encoder / controller error
flags instead of the procedure result, the axis error bits meant other things, and
Clear_Errors had no payload. So :func:`check_firmware` refuses anything but 0.6.x.

"Get_*" messages are sent by the ODrive at their ``*_msg_rate_ms`` or in answer to a
remote (RTR) frame with their id (:func:`encode_request`).

Longer than the house's ~400 lines: one encoder / decoder per message of the DBC that
either side uses, kept together so they can be read against the DBC in one place.

Over 400 lines: one codec function per CANSimple message, kept together so the file
reads against the DBC message by message.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import can

from hal.can.dbc import (
    AXIS_ERROR_NAMES,
    AXIS_STATE_NAMES,
    PROCEDURE_RESULT_NAMES,
    AxisState,
    ControlMode,
    InputMode,
    ODriveError,
    ProcedureResult,
)
from hal.errors import DriveError

# -- command ids (the DBC's Axis0 frame ids) --------------------------------------------
GET_VERSION = 0x00  # ODrive -> host, on RTR (or version_msg_rate_ms)
HEARTBEAT = 0x01  # ODrive -> host, periodic (heartbeat_msg_rate_ms, default 100 ms)
ESTOP = 0x02  # host -> ODrive, no payload
GET_ERROR = 0x03  # ODrive -> host: Active_Errors u32, Disarm_Reason u32
RXSDO = 0x04  # host -> ODrive: read / write an endpoint
TXSDO = 0x05  # ODrive -> host: an endpoint's value
ADDRESS = 0x06  # both ways: Node_ID u8, Serial_Number u48 (discovery)
SET_AXIS_STATE = 0x07  # host -> ODrive, Axis_Requested_State u32
GET_ENCODER_ESTIMATES = 0x09  # ODrive -> host, periodic (encoder_msg_rate_ms) or on RTR
SET_CONTROLLER_MODE = 0x0B  # host -> ODrive, Control_Mode u32, Input_Mode u32
SET_INPUT_TORQUE = 0x0E  # host -> ODrive, Input_Torque f32 (N m at the motor)
SET_LIMITS = 0x0F  # host -> ODrive, Velocity_Limit f32 rev/s, Current_Limit f32 A
GET_IQ = 0x14  # ODrive -> host: Iq_Setpoint f32 A, Iq_Measured f32 A
GET_TEMPERATURE = 0x15  # ODrive -> host: FET_Temperature f32, Motor_Temperature f32 (deg C)
GET_BUS_VOLTAGE_CURRENT = 0x17  # ODrive -> host: Bus_Voltage f32 V, Bus_Current f32 A
CLEAR_ERRORS = 0x18  # host -> ODrive, Identify u8
GET_TORQUES = 0x1C  # ODrive -> host: Torque_Target f32, Torque_Estimate f32 (N m)
GET_POWERS = 0x1D  # ODrive -> host: Electrical_Power f32, Mechanical_Power f32 (W)

COMMAND_NAMES: dict[int, str] = {
    GET_VERSION: "Get_Version",
    HEARTBEAT: "Heartbeat",
    ESTOP: "Estop",
    GET_ERROR: "Get_Error",
    RXSDO: "RxSdo",
    TXSDO: "TxSdo",
    ADDRESS: "Address",
    SET_AXIS_STATE: "Set_Axis_State",
    GET_ENCODER_ESTIMATES: "Get_Encoder_Estimates",
    SET_CONTROLLER_MODE: "Set_Controller_Mode",
    SET_INPUT_TORQUE: "Set_Input_Torque",
    SET_LIMITS: "Set_Limits",
    GET_IQ: "Get_Iq",
    GET_TEMPERATURE: "Get_Temperature",
    GET_BUS_VOLTAGE_CURRENT: "Get_Bus_Voltage_Current",
    CLEAR_ERRORS: "Clear_Errors",
    GET_TORQUES: "Get_Torques",
    GET_POWERS: "Get_Powers",
}

#: ODrive -> host messages whose two f32 signals this module decodes (low, high bytes)
FLOAT_PAIRS: dict[int, tuple[str, str]] = {
    GET_ENCODER_ESTIMATES: ("Pos_Estimate", "Vel_Estimate"),
    GET_IQ: ("Iq_Setpoint", "Iq_Measured"),
    GET_TEMPERATURE: ("FET_Temperature", "Motor_Temperature"),
    GET_BUS_VOLTAGE_CURRENT: ("Bus_Voltage", "Bus_Current"),
    GET_TORQUES: ("Torque_Target", "Torque_Estimate"),
    GET_POWERS: ("Electrical_Power", "Mechanical_Power"),
}

MAX_NODE_ID = 0x3F
SDO_READ, SDO_WRITE = 0, 1  # the DBC's Opcode table


class CanFrameError(DriveError, ValueError):
    """A CAN frame does not have the layout its command id promises."""


class FirmwareError(DriveError):
    """An ODrive runs firmware this backend does not speak (anything but 0.6.x)."""


def error_names(bits: int) -> list[str]:
    """Names of the set bits of an axis error, lowest bit first; a bit the tables do
    not name comes out as ``BIT_<n>``."""
    return [AXIS_ERROR_NAMES.get(1 << n, f"BIT_{n}") for n in range(32) if bits & (1 << n)]


def describe_error(bits: int) -> str:
    """Human-readable axis error: ``"DRV_FAULT|WATCHDOG_TIMER_EXPIRED (0x01000020)"``."""
    if not bits:
        return "no error"
    return f"{'|'.join(error_names(bits))} (0x{bits:08X})"


def describe_state(state: int) -> str:
    return AXIS_STATE_NAMES.get(int(state), f"state {state}")


def describe_result(result: int) -> str:
    return PROCEDURE_RESULT_NAMES.get(int(result), f"procedure result {result}")


# -- identifiers ----------------------------------------------------------------------
def arbitration_id(node_id: int, cmd_id: int) -> int:
    """11-bit identifier of command ``cmd_id`` for node ``node_id``."""
    if not 0 <= node_id <= MAX_NODE_ID:
        raise CanFrameError(f"node id must be in 0..{MAX_NODE_ID}, got {node_id}")
    if not 0 <= cmd_id <= 0x1F:
        raise CanFrameError(f"command id must be in 0..31, got {cmd_id}")
    return node_id << 5 | cmd_id


def split_id(arbitration: int) -> tuple[int, int]:
    """(node_id, cmd_id) of an 11-bit identifier."""
    return arbitration >> 5 & MAX_NODE_ID, arbitration & 0x1F


def _msg(node_id: int, cmd_id: int, data: bytes) -> can.Message:
    return can.Message(
        arbitration_id=arbitration_id(node_id, cmd_id), data=data, is_extended_id=False
    )


def _finite(*values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise CanFrameError(f"value must be finite, got {v!r}")


# -- host -> ODrive ---------------------------------------------------------------------
def encode_request(node_id: int, cmd_id: int) -> can.Message:
    """A remote (RTR) frame asking the ODrive for message ``cmd_id`` (a Get_* message);
    its DLC is the answer's length, 8."""
    return can.Message(
        arbitration_id=arbitration_id(node_id, cmd_id),
        is_extended_id=False,
        is_remote_frame=True,
        dlc=8,
    )


def encode_estop(node_id: int) -> can.Message:
    """Estop (0x02): no payload. The ODrive latches ESTOP_REQUESTED and idles."""
    return _msg(node_id, ESTOP, b"")


def encode_set_axis_state(node_id: int, state: int) -> can.Message:
    """Set_Axis_State (0x07), 8 bytes: Axis_Requested_State u32 @0."""
    return _msg(node_id, SET_AXIS_STATE, struct.pack("<I4x", int(state)))


def encode_set_controller_mode(
    node_id: int,
    control_mode: int = ControlMode.TORQUE_CONTROL,
    input_mode: int = InputMode.PASSTHROUGH,
) -> can.Message:
    """Set_Controller_Mode (0x0B): Control_Mode u32 at byte 0, Input_Mode u32 at byte 4."""
    return _msg(
        node_id, SET_CONTROLLER_MODE, struct.pack("<II", int(control_mode), int(input_mode))
    )


def encode_set_input_torque(node_id: int, torque_nm: float) -> can.Message:
    """Set_Input_Torque (0x0E), 8 bytes: Input_Torque f32 @0 (N m at the motor shaft)."""
    if not math.isfinite(torque_nm):
        raise CanFrameError(f"torque must be finite, got {torque_nm!r}")
    return _msg(node_id, SET_INPUT_TORQUE, struct.pack("<f4x", torque_nm))


def encode_set_limits(
    node_id: int, velocity_limit_rev_s: float, current_limit_a: float
) -> can.Message:
    """Set_Limits (0x0F), 8 bytes: Velocity_Limit f32 (rev/s of the motor) @0,
    Current_Limit f32 (A) @4."""
    _finite(velocity_limit_rev_s, current_limit_a)
    return _msg(node_id, SET_LIMITS, struct.pack("<ff", velocity_limit_rev_s, current_limit_a))


def encode_clear_errors(node_id: int, identify: bool = False) -> can.Message:
    """Clear_Errors (0x18): Identify u8 at byte 0 (1 blinks the LED). 1 byte."""
    return _msg(node_id, CLEAR_ERRORS, bytes([1 if identify else 0]))


#: struct codes of the endpoint types of ``flat_endpoints.json``
SDO_TYPES: dict[str, str] = {
    "bool": "?",
    "uint8": "B",
    "int8": "b",
    "uint16": "H",
    "int16": "h",
    "uint32": "I",
    "int32": "i",
    "float": "f",
}


def sdo_bytes(kind: str, value: float | int | bool) -> bytes:
    """The 4 value bytes of an SDO carrying ``value`` of type ``kind``."""
    try:
        code = SDO_TYPES[kind]
    except KeyError:
        raise CanFrameError(f"SDO type must be one of {sorted(SDO_TYPES)}, got {kind!r}") from None
    if code == "f":
        _finite(float(value))
    raw = struct.pack("<" + code, value)
    return raw + bytes(4 - len(raw))  # the DBC declares 8 bytes; the ODrive reads len(type)


def encode_sdo_write(
    node_id: int, endpoint_id: int, kind: str, value: float | int | bool
) -> can.Message:
    """RxSdo (0x04) write, 8 bytes: Opcode u8 = 1 @0, Endpoint_ID u16 @1, Reserved u8
    @3, Value @4 in the endpoint's type (``kind``: bool, uint32, float ...), zero-padded."""
    return _msg(
        node_id, RXSDO, struct.pack("<BHB", SDO_WRITE, endpoint_id, 0) + sdo_bytes(kind, value)
    )


def encode_sdo_read(node_id: int, endpoint_id: int) -> can.Message:
    """RxSdo (0x04) read, 8 bytes: Opcode 0, Endpoint_ID; the ODrive answers TxSdo."""
    return _msg(node_id, RXSDO, struct.pack("<BHB4x", SDO_READ, endpoint_id, 0))


# -- ODrive -> host ---------------------------------------------------------------------
@dataclass(frozen=True)
class Heartbeat:
    """Heartbeat (0x01), 8 bytes: Axis_Error u32 @0, Axis_State u8 @4,
    Procedure_Result u8 @5, Trajectory_Done_Flag u8 @6 (bit 0), byte 7 reserved."""

    axis_error: int
    axis_state: int
    procedure_result: int
    trajectory_done: bool


def encode_heartbeat(node_id: int, hb: Heartbeat) -> can.Message:
    return _msg(
        node_id,
        HEARTBEAT,
        struct.pack(
            "<IBBBx",
            hb.axis_error & 0xFFFFFFFF,
            hb.axis_state,
            hb.procedure_result,
            1 if hb.trajectory_done else 0,
        ),
    )


def decode_heartbeat(data: bytes | bytearray) -> Heartbeat:
    # 0.6 firmware sends 8 bytes; accept the 7 of a DBC that leaves out the reserved byte.
    if len(data) not in (7, 8):
        raise CanFrameError(f"Heartbeat needs 8 bytes, got {len(data)}")
    err, state, result, traj = struct.unpack_from("<IBBB", data)
    return Heartbeat(err, state, result, bool(traj & 1))


@dataclass(frozen=True)
class Version:
    """Get_Version (0x00), 8 bytes of u8: Protocol_Version, Hw major / minor / variant,
    Fw major / minor / revision / unreleased."""

    protocol: int
    hw: tuple[int, int, int]
    fw: tuple[int, int, int]
    unreleased: bool

    def __str__(self) -> str:
        fw = ".".join(map(str, self.fw)) + ("-dev" if self.unreleased else "")
        return f"firmware {fw} (hardware {'.'.join(map(str, self.hw))})"


def encode_version(node_id: int, v: Version) -> can.Message:
    return _msg(node_id, GET_VERSION, bytes([v.protocol, *v.hw, *v.fw, int(v.unreleased)]))


def decode_version(data: bytes | bytearray) -> Version:
    if len(data) != 8:
        raise CanFrameError(f"Get_Version needs 8 bytes, got {len(data)}")
    b = bytes(data)
    return Version(b[0], (b[1], b[2], b[3]), (b[4], b[5], b[6]), bool(b[7]))


def check_firmware(v: Version) -> str | None:
    """Why firmware ``v`` is refused, or None for 0.6.x (the only version spoken here)."""
    if v.fw[:2] == (0, 6):
        return None
    return f"{v} found, but Strata speaks ODrive CANSimple of firmware 0.6.x only"


def encode_address(node_id: int, serial: int) -> can.Message:
    """Address (0x06), 8 bytes: Node_ID u8 @0, Serial_Number u48 @1, byte 7 unused."""
    return _msg(
        node_id, ADDRESS, bytes([node_id]) + (serial & (2**48 - 1)).to_bytes(6, "little") + b"\0"
    )


def decode_address(data: bytes | bytearray) -> tuple[int, int]:
    """(Node_ID, Serial_Number) of an ODrive's Address answer."""
    if len(data) < 7:
        raise CanFrameError(f"Address needs 8 bytes, got {len(data)}")
    return data[0], int.from_bytes(bytes(data[1:7]), "little")


def encode_error(node_id: int, active_errors: int, disarm_reason: int) -> can.Message:
    """Get_Error (0x03), 8 bytes: Active_Errors u32 @0, Disarm_Reason u32 @4."""
    return _msg(node_id, GET_ERROR, struct.pack("<II", active_errors, disarm_reason))


def decode_error(data: bytes | bytearray) -> tuple[int, int]:
    """(Active_Errors, Disarm_Reason), both axis error bitfields."""
    if len(data) != 8:
        raise CanFrameError(f"Get_Error needs 8 bytes, got {len(data)}")
    a, d = struct.unpack("<II", data)
    return a, d


def decode_txsdo(data: bytes | bytearray) -> tuple[int, bytes]:
    """TxSdo (0x05): (Endpoint_ID, the 4 value bytes); see :func:`sdo_value`."""
    if len(data) < 5:
        raise CanFrameError(f"TxSdo needs 8 bytes, got {len(data)}")
    _, endpoint = struct.unpack_from("<BH", data)
    return endpoint, bytes(data[4:8]).ljust(4, b"\0")


def encode_txsdo(node_id: int, endpoint_id: int, raw: bytes) -> can.Message:
    return _msg(node_id, TXSDO, struct.pack("<BHB", 0, endpoint_id, 0) + raw[:4].ljust(4, b"\0"))


def decode_rxsdo(data: bytes | bytearray) -> tuple[int, int, bytes]:
    """RxSdo (what the emulator reads): (opcode, endpoint id, 4 value bytes)."""
    if len(data) < 4:
        raise CanFrameError(f"RxSdo needs 8 bytes, got {len(data)}")
    op, endpoint = struct.unpack_from("<BH", data)
    return op, endpoint, bytes(data[4:8]).ljust(4, b"\0")


def sdo_value(kind: str, raw: bytes) -> float | int | bool:
    """The value of type ``kind`` in an SDO's value bytes."""
    code = SDO_TYPES.get(kind)
    if code is None:
        raise CanFrameError(f"SDO type must be one of {sorted(SDO_TYPES)}, got {kind!r}")
    return struct.unpack_from("<" + code, raw)[0]  # type: ignore[no-any-return]


def encode_float_pair(node_id: int, cmd_id: int, a: float, b: float) -> can.Message:
    """A message of :data:`FLOAT_PAIRS`: its first signal f32 @0, the second @4."""
    return _msg(node_id, cmd_id, struct.pack("<ff", a, b))


def decode_float_pair(cmd_id: int, data: bytes | bytearray) -> tuple[float, float]:
    """The two f32 signals of a :data:`FLOAT_PAIRS` message (must be finite)."""
    if len(data) != 8:
        raise CanFrameError(f"{COMMAND_NAMES[cmd_id]} needs 8 bytes, got {len(data)}")
    a, b = struct.unpack("<ff", data)
    if not (math.isfinite(a) and math.isfinite(b)):
        raise CanFrameError(f"{COMMAND_NAMES[cmd_id]} carries non-finite values {a!r}, {b!r}")
    return a, b


def encode_encoder_estimates(node_id: int, pos_rev: float, vel_rev_s: float) -> can.Message:
    """Get_Encoder_Estimates (0x09), 8 bytes: Pos_Estimate f32 (rev) @0,
    Vel_Estimate f32 (rev/s) @4, both of the motor."""
    return encode_float_pair(node_id, GET_ENCODER_ESTIMATES, pos_rev, vel_rev_s)


def decode_encoder_estimates(data: bytes | bytearray) -> tuple[float, float]:
    """(position rev, velocity rev/s) of the motor."""
    return decode_float_pair(GET_ENCODER_ESTIMATES, data)


# -- what the emulator decodes --------------------------------------------------------------
def decode_set_axis_state(data: bytes | bytearray) -> int:
    if len(data) < 4:
        raise CanFrameError(f"Set_Axis_State needs 8 bytes, got {len(data)}")
    return struct.unpack_from("<I", data)[0]  # type: ignore[no-any-return]


def decode_set_controller_mode(data: bytes | bytearray) -> tuple[int, int]:
    if len(data) < 8:
        raise CanFrameError(f"Set_Controller_Mode needs 8 bytes, got {len(data)}")
    cm, im = struct.unpack_from("<II", data)
    return cm, im


def decode_set_input_torque(data: bytes | bytearray) -> float:
    if len(data) < 4:
        raise CanFrameError(f"Set_Input_Torque needs 8 bytes, got {len(data)}")
    t = struct.unpack_from("<f", data)[0]
    if not math.isfinite(t):
        raise CanFrameError(f"Set_Input_Torque carries {t!r}")
    return t  # type: ignore[no-any-return]


def decode_set_limits(data: bytes | bytearray) -> tuple[float, float]:
    """(velocity limit rev/s, current limit A)."""
    if len(data) < 8:
        raise CanFrameError(f"Set_Limits needs 8 bytes, got {len(data)}")
    v, c = struct.unpack_from("<ff", data)
    _finite(v, c)
    return v, c


__all__ = [  # the enums live with the DBC's tables; re-exported for the users of this module
    "AxisState",
    "ControlMode",
    "InputMode",
    "ODriveError",
    "ProcedureResult",
]
