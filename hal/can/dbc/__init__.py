"""ODrive's published CANSimple database (DBC) and the names in its value tables.

The DBC ships in this package (see ``README.md`` next to this file for its origin and
licence). :func:`database` loads it with cantools; :data:`AXIS_ERROR_NAMES`,
:data:`AXIS_STATE_NAMES`, :data:`PROCEDURE_RESULT_NAMES`, :data:`CONTROL_MODE_NAMES`
and :data:`INPUT_MODE_NAMES` are its value tables (value -> name), completed with the
few values later 0.6 firmware added (from the official ``odrive`` package's enums,
0.6.11), which the 0.6.10 DBC lacks.
"""

from __future__ import annotations

import enum
import functools
from importlib import resources
from typing import Any

#: file name of the shipped DBC, and the firmware version it describes
DBC_FILE = "odrive-cansimple-0.6.10.dbc"
DBC_FIRMWARE = (0, 6, 10)

# Values newer 0.6 firmware defines that the 0.6.10 DBC's tables do not name
# (odrive 0.6.11.post1, odrive/enums.py: ODriveError, AxisState, ProcedureResult).
_LATER_ERRORS = {0x00020000: "REQUESTED_CURRENT_TOO_HIGH"}
_LATER_STATES = {15: "HARMONIC_CALIBRATION", 16: "HARMONIC_CALIBRATION_COMMUTATION"}
_LATER_RESULTS = {16: "REQUESTED_CURRENT_TOO_HIGH"}


def dbc_text() -> str:
    """The DBC file's text."""
    return resources.files(__name__).joinpath(DBC_FILE).read_text(encoding="utf-8")


@functools.cache
def database() -> Any:
    """The DBC as a ``cantools.database.can.Database`` (loaded once)."""
    import cantools  # only needed here; protocol.py's codec is plain struct

    return cantools.database.load_string(dbc_text(), database_format="dbc")


def _choices(frame_id: int, signal: str) -> dict[int, str]:
    sig = database().get_message_by_frame_id(frame_id).get_signal_by_name(signal)
    return {int(k): str(v) for k, v in (sig.choices or {}).items()}


# Axis0's frames: command id == frame id for node 0 (see README: node ids)
AXIS_ERROR_NAMES: dict[int, str] = {**_choices(0x01, "Axis_Error"), **_LATER_ERRORS}
AXIS_STATE_NAMES: dict[int, str] = {**_choices(0x01, "Axis_State"), **_LATER_STATES}
PROCEDURE_RESULT_NAMES: dict[int, str] = {
    **_choices(0x01, "Procedure_Result"),
    **_LATER_RESULTS,
}
CONTROL_MODE_NAMES: dict[int, str] = _choices(0x0B, "Control_Mode")
INPUT_MODE_NAMES: dict[int, str] = _choices(0x0B, "Input_Mode")


# The same tables as enums for code to name values by (spelled out so that type checkers
# see the members); _agree() below fails the import if one differs from its table.
class AxisState(enum.IntEnum):
    """``ODrive.Axis.AxisState``: the DBC's Axis_State table (+ 15, 16 of later 0.6)."""

    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    SENSORLESS_CONTROL = 5
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11
    ENCODER_HALL_POLARITY_CALIBRATION = 12
    ENCODER_HALL_PHASE_CALIBRATION = 13
    ANTICOGGING_CALIBRATION = 14
    HARMONIC_CALIBRATION = 15
    HARMONIC_CALIBRATION_COMMUTATION = 16


class ControlMode(enum.IntEnum):
    """``ODrive.Controller.ControlMode``: the DBC's Control_Mode table."""

    VOLTAGE_CONTROL = 0
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2
    POSITION_CONTROL = 3


class InputMode(enum.IntEnum):
    """``ODrive.Controller.InputMode``: the DBC's Input_Mode table."""

    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    MIX_CHANNELS = 4
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6
    MIRROR = 7
    TUNING = 8


class ProcedureResult(enum.IntEnum):
    """``ODrive.ProcedureResult``: the DBC's Procedure_Result table (+ 16 of later 0.6)."""

    SUCCESS = 0
    BUSY = 1
    CANCELLED = 2
    DISARMED = 3
    NO_RESPONSE = 4
    POLE_PAIR_CPR_MISMATCH = 5
    PHASE_RESISTANCE_OUT_OF_RANGE = 6
    PHASE_INDUCTANCE_OUT_OF_RANGE = 7
    UNBALANCED_PHASES = 8
    INVALID_MOTOR_TYPE = 9
    ILLEGAL_HALL_STATE = 10
    TIMEOUT = 11
    HOMING_WITHOUT_ENDSTOP = 12
    INVALID_STATE = 13
    NOT_CALIBRATED = 14
    NOT_CONVERGING = 15
    REQUESTED_CURRENT_TOO_HIGH = 16


class ODriveError(enum.IntFlag):
    """``ODrive.Error``: the DBC's Axis_Error table (+ 0x00020000 of later 0.6), the
    bitfield of the heartbeat's Axis_Error and Get_Error's Active_Errors / Disarm_Reason."""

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
    REQUESTED_CURRENT_TOO_HIGH = 0x20000
    WATCHDOG_TIMER_EXPIRED = 0x1000000
    ESTOP_REQUESTED = 0x2000000
    SPINOUT_DETECTED = 0x4000000
    BRAKE_RESISTOR_DISARMED = 0x8000000
    THERMISTOR_DISCONNECTED = 0x10000000
    CALIBRATION_ERROR = 0x40000000


def _agree() -> None:
    pairs: list[tuple[type[enum.Enum], dict[int, str]]] = [
        (AxisState, AXIS_STATE_NAMES),
        (ControlMode, CONTROL_MODE_NAMES),
        (InputMode, INPUT_MODE_NAMES),
        (ProcedureResult, PROCEDURE_RESULT_NAMES),
        (ODriveError, {k: v for k, v in AXIS_ERROR_NAMES.items() if k}),
    ]
    for cls, table in pairs:
        members = {int(m.value): m.name for m in cls}
        if members != table:
            raise ImportError(f"{cls.__name__} disagrees with the DBC: {members} != {table}")


_agree()
