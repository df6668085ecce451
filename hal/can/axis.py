"""What the drive last heard from one ODrive axis (:class:`AxisNode`), and where each
float-pair answer goes in it. The rx loop (:mod:`hal.can.link`) writes it; the drive and
its service calls (:mod:`hal.can.service`) read it."""

from __future__ import annotations

from dataclasses import dataclass

from hal.can import protocol as p

WHEELS = ("left", "right")


@dataclass
class AxisNode:
    """What we last heard from one axis (times are ``time.monotonic()``)."""

    node_id: int
    hb_time: float | None = None
    axis_error: int = 0
    axis_state: int = p.AxisState.UNDEFINED
    procedure_result: int = p.ProcedureResult.SUCCESS
    trajectory_done: bool = False
    enc_time: float | None = None
    pos_rev: float = 0.0
    vel_rev_s: float = 0.0
    version: p.Version | None = None
    serial_number: int | None = None
    # Get_Error: time of the answer, and the time of the heartbeat error it answers
    err_time: float | None = None
    err_asked: float | None = None
    active_errors: int = 0
    disarm_reason: int = 0
    # low-rate telemetry (None until the first answer), motor side
    fet_temp_c: float | None = None
    motor_temp_c: float | None = None
    bus_voltage_v: float | None = None
    bus_current_a: float | None = None
    torque_target_nm: float | None = None
    torque_estimate_nm: float | None = None
    iq_setpoint_a: float | None = None
    iq_measured_a: float | None = None
    electrical_power_w: float | None = None
    mechanical_power_w: float | None = None


#: where each :data:`protocol.FLOAT_PAIRS` answer goes in :class:`AxisNode` (encoder aside)
PAIR_FIELDS = {
    p.GET_IQ: ("iq_setpoint_a", "iq_measured_a"),
    p.GET_TEMPERATURE: ("fet_temp_c", "motor_temp_c"),
    p.GET_BUS_VOLTAGE_CURRENT: ("bus_voltage_v", "bus_current_a"),
    p.GET_TORQUES: ("torque_target_nm", "torque_estimate_nm"),
    p.GET_POWERS: ("electrical_power_w", "mechanical_power_w"),
}
