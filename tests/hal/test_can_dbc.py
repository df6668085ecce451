"""The backend against ODrive's published CANSimple DBC (hal/can/dbc), through cantools.

* Every frame the backend sends in a session that uses all of its features (start-up
  with version check, SDO watchdog, Set_Limits; torque; telemetry requests; a fault and
  its Get_Error; estop; rearm; calibration; close) is decoded with the DBC: the
  message's sender must be the host ("Master"), its length the DBC's, and cantools'
  encoding of the decoded signals must give the same bytes. A remote frame must ask
  for a message the ODrive sends, with that message's length.
* Every message the DBC defines for the ODrive side is encoded by cantools and fed to
  the backend over the bus; the backend must take it (no garbage, no "foreign") and
  read the same values.
"""

from __future__ import annotations

import json
import math
import time

import can
import pytest
from can.interfaces.virtual import VirtualBus

from hal.can import dbc
from hal.can import protocol as p
from hal.can.drive import CanDriveConfig, CanWheelDrive
from hal.can.emulator import EmulatedODrive
from hal.drive import DriveConfig, DriveHealth
from tests.hal.conftest import wait_for

DB = dbc.database()
HOST = "Master"


def _dbc_message(cmd: int):
    """The DBC's message of command ``cmd`` (its Axis0 frame: id == cmd id)."""
    return DB.get_message_by_frame_id(cmd)


class RecordingBus(VirtualBus):
    """python-can's virtual bus that keeps every frame sent through it."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)
        super().send(msg, timeout)


def _check_host_frame(msg: can.Message) -> str:
    node, cmd = p.split_id(msg.arbitration_id)
    assert not msg.is_extended_id and node in (0, 1)
    m = _dbc_message(cmd)
    if msg.is_remote_frame:
        # a request: for a message the ODrive sends, as long as that message
        assert m.senders != [HOST], f"RTR for {m.name}, which the host sends"
        assert msg.dlc == m.length, f"RTR for {m.name} with DLC {msg.dlc}"
        return f"RTR {m.name}"
    assert m.senders == [HOST], f"the host sent {m.name}, which the DBC has the ODrive send"
    data = bytes(msg.data)
    assert len(data) == m.length, f"{m.name}: {len(data)} bytes, the DBC says {m.length}"
    values = m.decode(data, decode_choices=False, scaling=True)
    again = m.encode(values, scaling=True, strict=False)
    assert again == data, f"{m.name}: {data.hex()} re-encodes as {again.hex()}"
    return m.name


def test_every_frame_the_backend_sends_decodes_with_the_dbc(channel, tmp_path):
    endpoints = tmp_path / "flat_endpoints.json"
    buses: list[RecordingBus] = []

    def factory() -> can.BusABC:
        buses.append(RecordingBus(channel=channel, receive_own_messages=False))
        return buses[-1]

    with EmulatedODrive(channel, (0, 1), heartbeat_period_s=0.05) as emu:
        endpoints.write_text(json.dumps(emu.flat_endpoints()))
        cc = CanDriveConfig(
            interface="virtual",
            channel=channel,
            heartbeat_period_s=0.05,
            startup_timeout_s=1.0,
            telemetry_period_s=0.05,
            velocity_limit_rev_s=20.0,
            current_limit_a=8.0,
            flat_endpoints=str(endpoints),
        )
        drive = CanWheelDrive(cc, DriveConfig(), bus_factory=factory)
        with drive:
            for _ in range(10):
                drive.apply(0.2, -0.1)
                time.sleep(0.01)
            assert wait_for(lambda: drive.axis_report()[1]["bus_voltage_v"] is not None)
            emu.inject_error(1, p.ODriveError.DRV_FAULT)
            assert wait_for(lambda: drive.health is DriveHealth.FAULT)
            drive.rearm()
            drive.estop()
            drive.rearm()
            drive.stop()
            assert drive.calibrate(2.0) == ["SUCCESS", "SUCCESS"]
            drive.sdo_read(0, 1002, "bool")
    sent = [m for b in buses for m in b.sent]
    kinds = {_check_host_frame(m) for m in sent}
    # everything the backend can send was sent (and checked) in this session
    assert kinds == {
        "RTR Axis0_Get_Version",
        "RTR Axis0_Get_Error",
        "RTR Axis0_Get_Temperature",
        "RTR Axis0_Get_Bus_Voltage_Current",
        "RTR Axis0_Get_Torques",
        "Axis0_Estop",
        "Axis0_RxSdo",
        "Axis0_Set_Axis_State",
        "Axis0_Set_Controller_Mode",
        "Axis0_Set_Input_Torque",
        "Axis0_Set_Limits",
        "Axis0_Clear_Errors",
    }, kinds


# An example value for every signal of every ODrive-side message (raw, unscaled).
ODRIVE_SIDE = {
    "Axis0_Get_Version": {
        "Protocol_Version": 2,
        "Hw_Version_Major": 4,
        "Hw_Version_Minor": 4,
        "Hw_Version_Variant": 58,
        "Fw_Version_Major": 0,
        "Fw_Version_Minor": 6,
        "Fw_Version_Revision": 10,
        "Fw_Version_Unreleased": 0,
    },
    "Axis0_Heartbeat": {
        "Axis_Error": 0,
        "Axis_State": 8,
        "Procedure_Result": 5,
        "Trajectory_Done_Flag": 1,
    },
    "Axis0_Address": {"Node_ID": 1, "Serial_Number": 0x3866_3437_3033},
    "Axis0_Get_Error": {"Active_Errors": 0x20, "Disarm_Reason": 0x00020000},
    "Axis0_TxSdo": {"Reserved0": 0, "Endpoint_ID": 1001, "Reserved1": 0, "Value": 0x3E800000},
    "Axis0_Get_Encoder_Estimates": {"Pos_Estimate": 1.5, "Vel_Estimate": -0.25},
    "Axis0_Get_Iq": {"Iq_Setpoint": 2.5, "Iq_Measured": 2.25},
    "Axis0_Get_Temperature": {"FET_Temperature": 41.5, "Motor_Temperature": 55.25},
    "Axis0_Get_Bus_Voltage_Current": {"Bus_Voltage": 23.5, "Bus_Current": 1.25},
    "Axis0_Get_Torques": {"Torque_Target": 0.125, "Torque_Estimate": 0.0625},
    "Axis0_Get_Powers": {"Electrical_Power": 29.375, "Mechanical_Power": 12.5},
}


def test_the_dbc_lists_exactly_these_odrive_side_messages():
    odrive_side = {m.name for m in DB.messages if m.frame_id < 0x20 and m.senders != [HOST]}
    assert odrive_side == set(ODRIVE_SIDE)


def test_every_odrive_side_frame_kind_is_taken_by_the_backend(channel):
    # slow heartbeats and encoder estimates, so the fed ones are not overwritten at once
    with EmulatedODrive(channel, (0, 1), heartbeat_period_s=1.0, encoder_period_s=1.0):
        cc = CanDriveConfig(
            interface="virtual",
            channel=channel,
            heartbeat_period_s=1.0,
            encoder_timeout_s=2.0,
            startup_timeout_s=1.5,
            telemetry_period_s=0.0,
        )
        feeder = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        with CanWheelDrive(cc, DriveConfig()) as drive, feeder:
            for name, values in ODRIVE_SIDE.items():
                m = DB.get_message_by_name(name)
                data = m.encode(values, scaling=False)
                before = drive.stats
                node = 1
                arb = p.arbitration_id(node, m.frame_id)
                feeder.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
                assert wait_for(lambda b=before: drive.stats["rx_frames"] > b["rx_frames"])
                after = drive.stats
                assert after["rx_garbage"] == before["rx_garbage"], name
                assert after["rx_foreign"] == before["rx_foreign"], name
                if name == "Axis0_TxSdo":
                    continue  # an answer nobody asked for is dropped; sdo_read is tested below
                r = drive.axis_report()[1]
                if name == "Axis0_Get_Version":
                    assert r["firmware"] == "firmware 0.6.10 (hardware 4.4.58)"
                elif name == "Axis0_Heartbeat":
                    assert r["axis_state"] == "CLOSED_LOOP_CONTROL"
                    assert r["procedure_result"] == "POLE_PAIR_CPR_MISMATCH"
                    assert r["trajectory_done"] is True
                elif name == "Axis0_Address":
                    assert r["serial_number"] == 0x3866_3437_3033
                elif name == "Axis0_Get_Error":
                    assert r["active_errors"] == "DRV_FAULT (0x00000020)"
                    assert r["disarm_reason"] == "REQUESTED_CURRENT_TOO_HIGH (0x00020000)"
                elif name == "Axis0_Get_Encoder_Estimates":
                    assert drive.encoder_estimates()[1] == (1.5, -0.25)
                else:
                    for sig, v in values.items():
                        field = {
                            "FET_Temperature": "fet_temp_c",
                            "Motor_Temperature": "motor_temp_c",
                            "Bus_Voltage": "bus_voltage_v",
                            "Bus_Current": "bus_current_a",
                            "Torque_Target": "torque_target_nm",
                            "Torque_Estimate": "torque_estimate_nm",
                            "Iq_Setpoint": "iq_setpoint_a",
                            "Iq_Measured": "iq_measured_a",
                            "Electrical_Power": "electrical_power_w",
                            "Mechanical_Power": "mechanical_power_w",
                        }[sig]
                        assert r[field] == v, (name, sig)
            st = drive.state().right
            # direction -1 for the right wheel, gear 1: wheel torque = -motor torque
            assert (st.bus_voltage_v, st.fet_temp_c, st.motor_temp_c) == (23.5, 41.5, 55.25)
            assert st.bus_current_a == 1.25 and st.torque_estimate_nm == -0.0625


def test_the_enums_are_the_dbc_value_tables():
    hb = _dbc_message(p.HEARTBEAT)
    assert {int(k): str(v) for k, v in hb.get_signal_by_name("Axis_State").choices.items()} == {
        k: v for k, v in dbc.AXIS_STATE_NAMES.items() if k not in (15, 16)
    }
    assert {m.name for m in p.AxisState} >= {"SENSORLESS_CONTROL", "HARMONIC_CALIBRATION"}
    assert p.ODriveError(0x00020000).name == "REQUESTED_CURRENT_TOO_HIGH"
    assert p.ProcedureResult(16).name == "REQUESTED_CURRENT_TOO_HIGH"


@pytest.mark.parametrize("torque", [0.0, 0.5, -0.25, 1e-3, -3.75])
def test_torque_frames_round_trip_through_cantools(torque):
    m = _dbc_message(p.SET_INPUT_TORQUE)
    frame = p.encode_set_input_torque(0, torque)
    assert math.isclose(m.decode(bytes(frame.data))["Input_Torque"], torque, rel_tol=1e-6)
    assert m.encode({"Input_Torque": torque}) == bytes(frame.data)
