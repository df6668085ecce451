"""ODrive CANSimple frames: encode, decode, and error bits by name.

Layout followed: ODrive firmware **0.6.x** "CAN Protocol" page (docs.odriverobotics.com,
``can-protocol``, message table of ``can_simple``). Every frame is a classic CAN data
frame with an 11-bit identifier ``node_id << 5 | cmd_id`` (node 0..0x3F, command
0..0x1F); signals are little-endian, floats IEEE-754 single precision.

Where 0.5.x differs it is said next to the message: in 0.5.x the heartbeat's bytes 5..7
carried motor / encoder / controller error flags instead of the procedure result, the
axis error bits had other meanings (``AxisError`` of 0.5), and Clear_Errors had no
payload. Command ids and the other layouts used here are the same in both.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

import can

from hal.errors import DriveError

# -- command ids (0.6 message table) -----------------------------------------------
HEARTBEAT = 0x01  # ODrive -> host, periodic (heartbeat_msg_rate_ms, default 100 ms)
ESTOP = 0x02  # host -> ODrive, no payload
SET_AXIS_STATE = 0x07  # host -> ODrive, Axis_Requested_State u32
GET_ENCODER_ESTIMATES = 0x09  # ODrive -> host, periodic (encoder_msg_rate_ms) or on RTR
SET_CONTROLLER_MODE = 0x0B  # host -> ODrive, Control_Mode u32, Input_Mode u32
SET_INPUT_TORQUE = 0x0E  # host -> ODrive, Input_Torque f32 (N m at the motor)
CLEAR_ERRORS = 0x18  # host -> ODrive, Identify u8 (0.6; 0.5.x: no payload)

COMMAND_NAMES: dict[int, str] = {
    HEARTBEAT: "Heartbeat",
    ESTOP: "Estop",
    SET_AXIS_STATE: "Set_Axis_State",
    GET_ENCODER_ESTIMATES: "Get_Encoder_Estimates",
    SET_CONTROLLER_MODE: "Set_Controller_Mode",
    SET_INPUT_TORQUE: "Set_Input_Torque",
    CLEAR_ERRORS: "Clear_Errors",
}

MAX_NODE_ID = 0x3F


class CanFrameError(DriveError, ValueError):
    """A CAN frame does not have the layout its command id promises."""


class AxisState(enum.IntEnum):
    """``ODrive.Axis.AxisState`` (odrive/enums.py, 0.6)."""

    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11
    ENCODER_HALL_POLARITY_CALIBRATION = 12
    ENCODER_HALL_PHASE_CALIBRATION = 13
    ANTICOGGING_CALIBRATION = 14


class ControlMode(enum.IntEnum):
    """``ODrive.Controller.ControlMode``."""

    VOLTAGE_CONTROL = 0
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2
    POSITION_CONTROL = 3


class InputMode(enum.IntEnum):
    """``ODrive.Controller.InputMode``."""

    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    MIX_CHANNELS = 4
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6
    MIRROR = 7
    TUNING = 8


class ODriveError(enum.IntFlag):
    """``ODrive.Error`` (0.6): the axis error bitfield of the heartbeat."""

    INITIALIZING = 0x1
    SYSTEM_LEVEL = 0x2
    TIMING_ERROR = 0x4
    MISSING_ESTIMATE = 0x8
    BAD_CONFIG = 0x10
    DRV_FAULT = 0x20
    MISSING_INPUT = 0x40
    DC_BUS_OVER_VOLTAGE = 0x100
    DC_BUS_UNDER_VOLTAGE = 0x200
    DC_BUS_OVER_CURRENT = 0x400
    DC_BUS_OVER_REGEN_CURRENT = 0x800
    CURRENT_LIMIT_VIOLATION = 0x1000
    MOTOR_OVER_TEMP = 0x2000
    INVERTER_OVER_TEMP = 0x4000
    VELOCITY_LIMIT_VIOLATION = 0x8000
    POSITION_LIMIT_VIOLATION = 0x10000
    WATCHDOG_TIMER_EXPIRED = 0x1000000
    ESTOP_REQUESTED = 0x2000000
    SPINOUT_DETECTED = 0x4000000
    BRAKE_RESISTOR_DISARMED = 0x8000000
    THERMISTOR_DISCONNECTED = 0x10000000
    CALIBRATION_ERROR = 0x40000000


def error_names(bits: int) -> list[str]:
    """Names of the set bits of an axis error, lowest bit first; a bit the 0.6 table
    does not name comes out as ``BIT_<n>``."""
    names = []
    for n in range(32):
        b = 1 << n
        if bits & b:
            try:
                names.append(ODriveError(b).name or f"BIT_{n}")
            except ValueError:
                names.append(f"BIT_{n}")
    return names


def describe_error(bits: int) -> str:
    """Human-readable axis error: ``"DRV_FAULT|WATCHDOG_TIMER_EXPIRED (0x01000020)"``."""
    if not bits:
        return "no error"
    return f"{'|'.join(error_names(bits))} (0x{bits:08X})"


def describe_state(state: int) -> str:
    try:
        return AxisState(state).name
    except ValueError:
        return f"state {state}"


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


# -- host -> ODrive ---------------------------------------------------------------------
def encode_estop(node_id: int) -> can.Message:
    """Estop (0x02): no payload. The ODrive latches ESTOP_REQUESTED and idles."""
    return _msg(node_id, ESTOP, b"")


def encode_set_axis_state(node_id: int, state: int) -> can.Message:
    """Set_Axis_State (0x07): Axis_Requested_State u32 at byte 0 (4 bytes)."""
    return _msg(node_id, SET_AXIS_STATE, struct.pack("<I", int(state)))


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
    """Set_Input_Torque (0x0E): Input_Torque f32 (N m at the motor shaft), 4 bytes."""
    if not math.isfinite(torque_nm):
        raise CanFrameError(f"torque must be finite, got {torque_nm!r}")
    return _msg(node_id, SET_INPUT_TORQUE, struct.pack("<f", torque_nm))


def encode_clear_errors(node_id: int, identify: bool = False) -> can.Message:
    """Clear_Errors (0x18): Identify u8 at byte 0 (0.6; 1 blinks the LED). 1 byte."""
    return _msg(node_id, CLEAR_ERRORS, bytes([1 if identify else 0]))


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


def encode_encoder_estimates(node_id: int, pos_rev: float, vel_rev_s: float) -> can.Message:
    """Get_Encoder_Estimates (0x09), 8 bytes: Pos_Estimate f32 (rev) @0,
    Vel_Estimate f32 (rev/s) @4, both of the motor."""
    return _msg(node_id, GET_ENCODER_ESTIMATES, struct.pack("<ff", pos_rev, vel_rev_s))


def decode_encoder_estimates(data: bytes | bytearray) -> tuple[float, float]:
    """(position rev, velocity rev/s) of the motor."""
    if len(data) != 8:
        raise CanFrameError(f"Get_Encoder_Estimates needs 8 bytes, got {len(data)}")
    pos, vel = struct.unpack("<ff", data)
    if not (math.isfinite(pos) and math.isfinite(vel)):
        raise CanFrameError(f"Get_Encoder_Estimates carries non-finite values {pos!r}, {vel!r}")
    return pos, vel


# -- what the emulator decodes --------------------------------------------------------------
def decode_set_axis_state(data: bytes | bytearray) -> int:
    if len(data) < 4:
        raise CanFrameError(f"Set_Axis_State needs 4 bytes, got {len(data)}")
    return struct.unpack_from("<I", data)[0]


def decode_set_controller_mode(data: bytes | bytearray) -> tuple[int, int]:
    if len(data) < 8:
        raise CanFrameError(f"Set_Controller_Mode needs 8 bytes, got {len(data)}")
    cm, im = struct.unpack_from("<II", data)
    return cm, im


def decode_set_input_torque(data: bytes | bytearray) -> float:
    if len(data) < 4:
        raise CanFrameError(f"Set_Input_Torque needs 4 bytes, got {len(data)}")
    t = struct.unpack_from("<f", data)[0]
    if not math.isfinite(t):
        raise CanFrameError(f"Set_Input_Torque carries {t!r}")
    return t
