"""The two-wheel torque drive over CAN: two ODrive axes speaking CANSimple (fw 0.6).

Threads, and why:

* **tx loop** - the only sender. It sends the torque setpoint whenever it changes and
  again every ``setpoint_period_s`` while the axes are engaged, plus state-change frames
  in the order they were asked for (so "zero torque" always leaves before "idle"). It
  takes no lock that anything else holds for long, so nothing can block the setpoints.
  A full transmit queue (ENOBUFS) is retried for ``tx_retry_s``, then the frame is
  counted as dropped; never fatal.
* **rx loop** - decodes heartbeats and encoder estimates. Malformed frames are counted.
* **supervisor** - notices a bus error or a dead rx thread, reports it as the bus state,
  and reopens the bus with exponential backoff.

Start-up, in order: heartbeats from both axes; Get_Version (refused unless firmware
0.6.x); encoder estimates; the ODrive's own watchdog through SDO (when
``can.flat_endpoints`` names the firmware's ``flat_endpoints.json``); Set_Limits (when
configured); Clear_Errors, torque mode, zero torque, closed loop. A failure names the
axis's procedure result and disarm reason (Get_Error).

Stop latency: the command timeout is the base class's, but its watchdog looks every
``watchdog_period_s`` and only after the timeout has passed, so the tx loop zeroes the
setpoint by itself ``stop_margin_s`` before a command's age reaches
``command_timeout_s``: the zero frame is on the bus within the timeout
(``bench/can_latency.py`` measures it).

Telemetry: every ``telemetry_period_s`` the tx loop asks (RTR) for Get_Temperature,
Get_Bus_Voltage_Current and Get_Torques; the answers go into each wheel's state.

This module is longer than the house's ~400 lines: one class whose threads share the
per-axis state, and splitting it would spread that state's locking over files.

A drive is alive by the age of its last heartbeat: CAN has no connections, a successful
send proves nothing. Missing heartbeats (> ``heartbeat_missing_periods`` periods), an
axis error or a bus error fault the drive (both wheels stopped, torque refused until
:meth:`rearm`), with the reason decoded.

Units: wheel torques N m (positive drives the robot forward), wheel angles rad, rates
rad/s. On the wire torques are N m at the motor and positions motor revolutions:
``motor = direction * wheel * (1 / gear_ratio)`` for torque,
``wheel_angle = direction * 2 pi * motor_rev / gear_ratio``.
"""

from __future__ import annotations

import collections
import errno
import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from hal.can import protocol as p
from hal.can.config import CanDriveConfig  # the [can] table; re-exported here
from hal.drive import DriveConfig, WheelDrive, WheelSample
from hal.errors import ConfigError, DriveError, DriveTimeoutError

log = logging.getLogger(__name__)

WHEELS = ("left", "right")
TWO_PI = 2.0 * math.pi


@dataclass
class _Node:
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


#: where each :data:`protocol.FLOAT_PAIRS` answer goes in :class:`_Node` (encoder aside)
_PAIR_FIELDS = {
    p.GET_IQ: ("iq_setpoint_a", "iq_measured_a"),
    p.GET_TEMPERATURE: ("fet_temp_c", "motor_temp_c"),
    p.GET_BUS_VOLTAGE_CURRENT: ("bus_voltage_v", "bus_current_a"),
    p.GET_TORQUES: ("torque_target_nm", "torque_estimate_nm"),
    p.GET_POWERS: ("electrical_power_w", "mechanical_power_w"),
}
#: while idle the zero setpoint is resent this often (s): it feeds the ODrives' own
#: watchdogs (every frame to an axis does), which firmware may trip in idle too; a
#: watchdog timeout should be well above it (can.odrive_watchdog_s >= 0.1)
IDLE_FEED_S = 0.05
#: what the tx loop asks for every telemetry_period_s
TELEMETRY = (p.GET_TEMPERATURE, p.GET_BUS_VOLTAGE_CURRENT, p.GET_TORQUES)
#: how long a fault waits for the Get_Error answer that names its disarm reason (the
#: axis with the error has disarmed itself; the other one is stopped at most this late)
ERROR_READ_S = 0.1


class CanWheelDrive(WheelDrive):
    """Two ODrive axes over python-can. See the module docstring for the threads.

    ``bus_factory`` (default ``can.Bus(interface=, channel=, bitrate=)``) opens the bus;
    it is called again on every reopen.
    """

    def __init__(
        self,
        can_config: CanDriveConfig | None = None,
        config: DriveConfig | None = None,
        bus_factory: Callable[[], can.BusABC] | None = None,
    ) -> None:
        super().__init__(config)
        self.can_config = cc = can_config or CanDriveConfig()
        self._bus_factory = bus_factory or self._default_bus
        self._bus: can.BusABC | None = None
        self._nodes = [_Node(n) for n in cc.node_ids]
        self._by_id = {n: i for i, n in enumerate(cc.node_ids)}
        self._motor_per_wheel = [d / cc.gear_ratio for d in cc.direction]
        self._stats.update(
            {
                "tx_frames": 0,
                "tx_retries": 0,
                "tx_dropped": 0,
                "tx_errors": 0,
                "rx_frames": 0,
                "rx_garbage": 0,
                "rx_foreign": 0,
                "bus_errors": 0,
                "bus_reopens": 0,
                "setpoint_expired": 0,
            }
        )
        # Setpoint (motor N m) and the ordered queue the tx loop drains; None in the
        # queue means "send the current setpoint here".
        self._tx_lock = threading.Lock()
        self._tx_wake = threading.Event()
        self._txq: collections.deque[can.Message | None] = collections.deque()
        self._setpoint = (0.0, 0.0)
        self._last_setpoint_tx = 0.0
        # monotonic time at which the tx loop zeroes a non-zero setpoint by itself
        self._stop_at: float | None = None
        self._engaging = False  # start-up is waiting for closed loop
        # while idle, the (zero) setpoint still goes out this often: it feeds an ODrive
        # watchdog, which the firmware may latch in idle as well (0.5.x did)
        self._idle_feed_s: float | None = None
        # SDO answers: (node, endpoint id) -> value bytes, and who waits for them
        self._sdo_cond = threading.Condition()
        self._sdo_answers: dict[tuple[int, int], bytes] = {}
        self._bus_status = "closed"
        self._bus_fault = ""  # latched bus error reason, cleared by rearm
        self._bus_broken = threading.Event()
        self._stop = threading.Event()
        self._threads: dict[str, threading.Thread] = {}
        self._rx_thread: threading.Thread | None = None

    # -- WheelDrive hooks -----------------------------------------------------------------
    def _connect(self) -> None:
        cc = self.can_config
        self._stop.clear()
        # an ODrive watchdog enabled with odrivetool is fed too (see IDLE_FEED_S)
        self._idle_feed_s = IDLE_FEED_S
        try:
            self._open_bus()
        except Exception as exc:  # python-can raises CanError, OSError or ValueError here
            raise DriveError(
                f"cannot open CAN bus {cc.interface}/{cc.channel}: {exc} "
                "(is the interface up? deploy/can-up.sh)"
            ) from exc
        self._start("tx", self._tx_loop)
        self._start("supervisor", self._supervise)
        try:
            self._wait(
                lambda: all(n.hb_time is not None for n in self._nodes),
                cc.startup_timeout_s,
                lambda: (
                    "no heartbeat at start-up from "
                    + ", ".join(
                        self._name(i) for i, n in enumerate(self._nodes) if n.hb_time is None
                    )
                ),
            )
            self._check_versions()
            self._wait(
                lambda: all(n.enc_time is not None for n in self._nodes),
                cc.encoder_timeout_s,
                lambda: (
                    "no encoder estimates at start-up from "
                    + ", ".join(
                        self._name(i) for i, n in enumerate(self._nodes) if n.enc_time is None
                    )
                    + " (set axis.config.can.encoder_msg_rate_ms on the ODrive, e.g. 10)"
                ),
            )
            self._set_odrive_watchdog()
            if cc.velocity_limit_rev_s > 0 and cc.current_limit_a > 0:
                self.set_limits(cc.velocity_limit_rev_s, cc.current_limit_a)
            self._send_all(p.encode_clear_errors)
            # resend the (zero) setpoint while waiting: it feeds the ODrives' watchdogs
            # until a heartbeat (maybe a long period away) confirms closed loop
            self._engaging = True
            self._configure_and_engage()
            t_engage = time.monotonic()
            ok = self._wait(lambda: all(self._fresh_closed_loop()), cc.startup_timeout_s, None)
            self._engaging = False
            if not ok:
                self._read_errors(t_engage)
                raise DriveTimeoutError(
                    "; ".join(
                        f"{self._name(i)} refused closed loop: {self._detail(i)}"
                        for i, ok in enumerate(self._fresh_closed_loop())
                        if not ok
                    )
                )
        except BaseException:
            self._engaging = False
            self._shutdown_threads()
            raise
        self._engaged = True  # start-up enters closed loop; the base class tracks it from here
        log.info(
            "CAN drive ready on %s/%s, nodes %s, %s",
            cc.interface,
            cc.channel,
            list(cc.node_ids),
            ", ".join(str(n.version) for n in self._nodes),
        )

    def _check_versions(self) -> None:
        """Ask every axis for Get_Version; refuse (one line) anything but 0.6.x."""
        cc = self.can_config
        end = time.monotonic() + cc.startup_timeout_s
        while time.monotonic() < end and any(n.version is None for n in self._nodes):
            self._send_all(lambda n: p.encode_request(n, p.GET_VERSION))
            self._wait(
                lambda: all(n.version is not None for n in self._nodes),
                min(0.1, max(0.0, end - time.monotonic())),
                None,
            )
        problems = []
        for i, n in enumerate(self._nodes):
            if n.version is None:
                problems.append(
                    f"{self._name(i)}: no Get_Version answer in {cc.startup_timeout_s:.1f} s "
                    "(firmware before 0.6 has none); Strata speaks ODrive CANSimple of "
                    "firmware 0.6.x only"
                )
            elif (why := p.check_firmware(n.version)) is not None:
                problems.append(f"{self._name(i)}: {why}")
        if problems:
            raise p.FirmwareError("; ".join(problems))

    def _close(self) -> None:
        # The base class queued zero torque then idle; let the tx loop send them first.
        self._idle_feed_s = None
        self._wait_tx_drained(0.5)
        self._shutdown_threads()
        self._bus_status = "closed"

    def _apply(self, left_nm: float, right_nm: float) -> None:
        k = self._motor_per_wheel
        timeout = self.config.command_timeout_s - self.can_config.stop_margin_s
        with self._tx_lock:
            # "+ 0.0" turns -0.0 into 0.0, so a zero command is the same bytes on both wheels.
            self._setpoint = (left_nm * k[0] + 0.0, right_nm * k[1] + 0.0)
            nonzero = self._setpoint != (0.0, 0.0)
            self._stop_at = time.monotonic() + max(timeout, 0.0) if nonzero else None
            if not self._txq or self._txq[-1] is not None:
                self._txq.append(None)
        self._tx_wake.set()

    def _engage(self, on: bool) -> None:
        if on:
            self._configure_and_engage()
        else:
            self._send_all(lambda n: p.encode_set_axis_state(n, p.AxisState.IDLE))

    def _check_health(self) -> str | None:
        cc = self.can_config
        if self._bus_fault:
            return self._bus_fault
        now = time.monotonic()
        limit = cc.heartbeat_missing_periods * cc.heartbeat_period_s
        for i, n in enumerate(self._nodes):
            if n.hb_time is None or now - n.hb_time > limit:
                age = "ever" if n.hb_time is None else f"{now - n.hb_time:.2f} s"
                return (
                    f"no heartbeat from {self._name(i)} for {age} (limit {limit:.2f} s; "
                    f"last heard: {self._detail(i)})"
                )
        for i, n in enumerate(self._nodes):
            if n.enc_time is None or now - n.enc_time > cc.encoder_timeout_s:
                age = "ever" if n.enc_time is None else f"{now - n.enc_time:.2f} s"
                return f"no encoder estimates from {self._name(i)} for {age} ({self._detail(i)})"
        for i, n in enumerate(self._nodes):
            if n.axis_error:
                # The ODrive has disarmed itself already; wait a moment for the Get_Error
                # answer (asked for by the rx loop) so the fault names the disarm reason.
                asked = n.err_asked
                answered = n.err_time is not None and asked is not None and n.err_time >= asked
                if not answered and asked is not None and now - asked < ERROR_READ_S:
                    continue
                return (
                    f"{self._name(i)} axis error {p.describe_error(n.axis_error)}: "
                    + self._detail(i, with_error=False)
                )
        return None

    def _clear_errors(self) -> None:
        cc = self.can_config
        self._bus_fault = ""
        self._send_all(p.encode_clear_errors)
        # Wait for a heartbeat sent after the clear, so rearm() returns on fresh news and
        # a stale error bit does not fault the drive again at once.
        t0 = time.monotonic()
        for n in self._nodes:
            n.axis_error = 0 if n.hb_time is not None else n.axis_error
            n.err_asked = None
        self._wait(
            lambda: all(n.hb_time is not None and n.hb_time > t0 for n in self._nodes),
            cc.heartbeat_period_s * 2.5,
            None,
        )

    def _read_state(self) -> tuple[WheelSample, WheelSample]:
        out = []
        cc = self.can_config
        for i, n in enumerate(self._nodes):
            k = cc.direction[i] * TWO_PI / cc.gear_ratio
            est = n.torque_estimate_nm
            out.append(
                WheelSample(
                    n.pos_rev * k + 0.0,
                    n.vel_rev_s * k + 0.0,
                    self._applied[i],
                    bus_voltage_v=n.bus_voltage_v,
                    bus_current_a=n.bus_current_a,
                    motor_temp_c=n.motor_temp_c,
                    fet_temp_c=n.fet_temp_c,
                    # wheel torque = motor torque * direction * gear ratio
                    torque_estimate_nm=None
                    if est is None
                    else est * cc.direction[i] * cc.gear_ratio,
                )
            )
        return out[0], out[1]

    def _bus_state(self) -> str:
        return self._bus_status

    # -- extra public API ---------------------------------------------------------------
    def estop(self) -> None:
        """Send CANSimple Estop to both axes (they latch ESTOP_REQUESTED and idle) and
        fault the drive; :meth:`rearm` clears it."""
        self._send_all(p.encode_estop)
        self.fault("emergency stop requested")

    def axis_report(self) -> list[dict[str, Any]]:
        """Per wheel: node id, heartbeat age s, firmware, axis state, decoded error, the
        heartbeat's procedure result and trajectory-done flag, the last Get_Error's
        active errors and disarm reason, and the telemetry (motor side, None until read)."""
        now = time.monotonic()
        return [
            {
                "wheel": self._name(i),
                "node_id": n.node_id,
                "heartbeat_age_s": None if n.hb_time is None else now - n.hb_time,
                "firmware": None if n.version is None else str(n.version),
                "serial_number": n.serial_number,
                "axis_state": p.describe_state(n.axis_state),
                "axis_error": p.describe_error(n.axis_error),
                "procedure_result": p.describe_result(n.procedure_result),
                "trajectory_done": n.trajectory_done,
                "active_errors": None if n.err_time is None else p.describe_error(n.active_errors),
                "disarm_reason": None if n.err_time is None else p.describe_error(n.disarm_reason),
                **{f: getattr(n, f) for pair in _PAIR_FIELDS.values() for f in pair},
            }
            for i, n in enumerate(self._nodes)
        ]

    def set_limits(self, velocity_limit_rev_s: float, current_limit_a: float) -> None:
        """Set_Limits to both axes: velocity limit (motor rev/s) and current limit (A)."""
        self._send_all(lambda n: p.encode_set_limits(n, velocity_limit_rev_s, current_limit_a))

    def sdo_write(self, wheel: int, endpoint_id: int, kind: str, value: float | int | bool) -> None:
        """Write ``value`` of type ``kind`` (flat_endpoints.json's type) to an endpoint of
        wheel ``wheel`` (0 left, 1 right). The ODrive does not confirm; read it back."""
        node = self._nodes[wheel].node_id
        self._send_frame(p.encode_sdo_write(node, endpoint_id, kind, value))

    def sdo_read(self, wheel: int, endpoint_id: int, kind: str, timeout_s: float = 0.2) -> Any:
        """Read an endpoint of wheel ``wheel``; raises :class:`DriveTimeoutError` when
        the ODrive does not answer within ``timeout_s``."""
        node = self._nodes[wheel].node_id
        key = (node, endpoint_id)
        with self._sdo_cond:
            self._sdo_answers.pop(key, None)
        self._send_frame(p.encode_sdo_read(node, endpoint_id))
        with self._sdo_cond:
            if not self._sdo_cond.wait_for(lambda: key in self._sdo_answers, timeout_s):
                raise DriveTimeoutError(
                    f"{self._name(wheel)}: no answer to SDO read of endpoint {endpoint_id}"
                )
            raw = self._sdo_answers.pop(key)
        return p.sdo_value(kind, raw)

    def calibrate(self, timeout_s: float = 30.0) -> list[str]:
        """Run FULL_CALIBRATION_SEQUENCE on both axes (drive must be disengaged: call
        :meth:`stop` first) and wait until both are back in IDLE. Returns per wheel the
        procedure result (with the disarm reason when it failed)."""
        if self._engaged:
            raise DriveError("calibrate() needs idle axes; call stop() first")
        t0 = time.monotonic()
        self._send_all(lambda n: p.encode_set_axis_state(n, p.AxisState.FULL_CALIBRATION_SEQUENCE))
        hb = self.can_config.heartbeat_period_s
        # first a heartbeat that shows the sequence running (or already refused), then idle
        self._wait(
            lambda: all(n.hb_time and n.hb_time > t0 + hb for n in self._nodes), 3 * hb + 0.5, None
        )
        self._wait(
            lambda: all(
                n.axis_state == p.AxisState.IDLE and n.procedure_result != p.ProcedureResult.BUSY
                for n in self._nodes
            ),
            timeout_s,
            lambda: "calibration did not finish: " + self._axis_summary(),
        )
        self._read_errors(t0)
        out = []
        for i, n in enumerate(self._nodes):
            if n.procedure_result == p.ProcedureResult.SUCCESS:
                out.append("SUCCESS")
            else:
                out.append(
                    f"{p.describe_result(n.procedure_result)}, disarm reason {self._disarm(i)}"
                )
        return out

    @property
    def motor_setpoint_nm(self) -> tuple[float, float]:
        """The torque setpoint the tx loop sends, N m at each motor."""
        with self._tx_lock:
            return self._setpoint

    def encoder_estimates(self) -> list[tuple[float, float]]:
        """The last encoder estimates per wheel as received: motor rev, motor rev/s."""
        return [(n.pos_rev, n.vel_rev_s) for n in self._nodes]

    def wheel_speeds_m_s(self) -> tuple[float, float]:
        """Ground speed of each wheel, m/s (positive forward)."""
        left, right = self._read_state()
        r = self.can_config.wheel_radius_m
        return left.velocity_rad_s * r, right.velocity_rad_s * r

    # -- internals ----------------------------------------------------------------------
    def _name(self, i: int) -> str:
        return f"{WHEELS[i]} wheel (node {self._nodes[i].node_id})"

    def _axis_summary(self) -> str:
        return "; ".join(f"{self._name(i)}: {self._detail(i)}" for i in range(len(self._nodes)))

    def _disarm(self, i: int) -> str:
        n = self._nodes[i]
        return "not read" if n.err_time is None else p.describe_error(n.disarm_reason)

    def _detail(self, i: int, with_error: bool = True) -> str:
        """State, procedure result, disarm reason (and axis error) of axis ``i``."""
        n = self._nodes[i]
        out = (
            f"state {p.describe_state(n.axis_state)}, procedure result "
            f"{p.describe_result(n.procedure_result)}, disarm reason {self._disarm(i)}"
        )
        if n.axis_error and with_error:
            out += f", axis error {p.describe_error(n.axis_error)}"
        return out

    def _read_errors(self, since: float, timeout_s: float = 0.3) -> None:
        """Ask every axis for Get_Error and wait (up to ``timeout_s``) for answers
        newer than ``since``."""
        self._send_all(lambda n: p.encode_request(n, p.GET_ERROR))
        self._wait(
            lambda: all(n.err_time is not None and n.err_time > since for n in self._nodes),
            timeout_s,
            None,
        )

    def _set_odrive_watchdog(self) -> None:
        """The ODrive's own watchdog through SDO, so a hung robot computer stops the
        wheels even when this process cannot. Needs the firmware's flat_endpoints.json:
        endpoint ids differ between firmware versions and boards."""
        cc = self.can_config
        if not cc.flat_endpoints:
            log.warning(
                "CAN drive: the ODrives' own watchdog is not set (can.flat_endpoints not "
                "given); only this process stops the wheels on a command timeout"
            )
            return
        ids = load_endpoints(cc.flat_endpoints, [n.version for n in self._nodes])
        timeout_id, timeout_kind = ids["axis0.config.watchdog_timeout"]
        enable_id, enable_kind = ids["axis0.config.enable_watchdog"]
        enable = cc.odrive_watchdog_s > 0
        for i in range(len(self._nodes)):
            if enable:
                self.sdo_write(i, timeout_id, timeout_kind, cc.odrive_watchdog_s)
            self.sdo_write(i, enable_id, enable_kind, enable)
            got_on = self.sdo_read(i, enable_id, enable_kind)
            got_t = self.sdo_read(i, timeout_id, timeout_kind)
            if bool(got_on) != enable or (enable and abs(got_t - cc.odrive_watchdog_s) > 1e-6):
                raise DriveError(
                    f"{self._name(i)}: the ODrive's watchdog reads back enabled={got_on}, "
                    f"timeout {got_t} s after writing {enable}, {cc.odrive_watchdog_s} s"
                )
        if enable:
            self._idle_feed_s = min(IDLE_FEED_S, cc.odrive_watchdog_s / 4)
        log.info("CAN drive: ODrive watchdogs %s", f"{cc.odrive_watchdog_s} s" if enable else "off")

    def _send_frame(self, msg: can.Message) -> None:
        with self._tx_lock:
            self._txq.append(msg)
        self._tx_wake.set()

    def _fresh_closed_loop(self) -> list[bool]:
        return [n.axis_state == p.AxisState.CLOSED_LOOP_CONTROL for n in self._nodes]

    def _default_bus(self) -> can.BusABC:
        cc = self.can_config
        kwargs: dict[str, Any] = {"interface": cc.interface, "channel": cc.channel}
        if cc.interface not in ("socketcan", "virtual"):
            kwargs["bitrate"] = cc.bitrate  # socketcan's bitrate is set with `ip link`
        if cc.interface == "virtual":
            kwargs["receive_own_messages"] = False
        return can.Bus(**kwargs)

    def _configure_and_engage(self) -> None:
        self._send_all(
            lambda n: p.encode_set_controller_mode(
                n, p.ControlMode.TORQUE_CONTROL, p.InputMode.PASSTHROUGH
            )
        )
        self._apply(0.0, 0.0)  # a zero setpoint before the axes go live
        self._send_all(lambda n: p.encode_set_axis_state(n, p.AxisState.CLOSED_LOOP_CONTROL))

    def _send_all(self, make: Callable[[int], can.Message]) -> None:
        with self._tx_lock:
            for n in self._nodes:
                self._txq.append(make(n.node_id))
        self._tx_wake.set()

    def _wait(
        self, cond: Callable[[], bool], timeout: float, reason: Callable[[], str] | None
    ) -> bool:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                if reason is None:
                    return False
                raise DriveTimeoutError(reason())
            time.sleep(0.002)
        return True

    def _wait_tx_drained(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._tx_lock:
                if not self._txq:
                    return
            if not self._threads.get("tx") or not self._threads["tx"].is_alive():
                return
            time.sleep(0.001)
        log.warning("CAN drive: %d frames still queued at close", len(self._txq))

    def _start(self, name: str, target: Callable[[], None]) -> threading.Thread:
        t = threading.Thread(target=target, name=f"can-drive-{name}", daemon=True)
        self._threads[name] = t
        t.start()
        return t

    def _shutdown_threads(self) -> None:
        self._stop.set()
        self._tx_wake.set()
        for t in list(self._threads.values()) + ([self._rx_thread] if self._rx_thread else []):
            if t is not threading.current_thread():
                t.join(timeout=1.0)
        self._threads.clear()
        self._rx_thread = None
        bus, self._bus = self._bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # closing must not fail on an already broken bus
                log.exception("CAN drive: bus shutdown failed")

    # bus and receive side -----------------------------------------------------------------
    def _open_bus(self) -> None:
        self._bus = self._bus_factory()
        self._bus_broken.clear()
        self._bus_status = "ok"
        self._rx_thread = threading.Thread(
            target=self._rx_loop, args=(self._bus,), name="can-drive-rx", daemon=True
        )
        self._rx_thread.start()

    def _bus_error(self, reason: str) -> None:
        """Called from any thread when the bus misbehaves: report, fault, reopen."""
        if self._bus_broken.is_set():
            return
        self._stats["bus_errors"] += 1
        self._bus_status = f"error: {reason}"
        self._bus_fault = f"CAN bus error: {reason}"
        log.error("CAN drive: bus error: %s", reason)
        self._bus_broken.set()

    def _rx_loop(self, bus: can.BusABC) -> None:
        try:
            while not self._stop.is_set() and not self._bus_broken.is_set():
                try:
                    msg = bus.recv(timeout=0.05)
                except (can.CanError, OSError, ValueError) as exc:
                    self._bus_error(f"receive failed: {exc}")
                    return
                if msg is not None:
                    self._on_frame(msg)
        except Exception as exc:  # a bug must not kill the receive side silently
            log.exception("CAN drive: receive thread died")
            self._bus_error(f"receive thread died: {exc}")

    def _on_frame(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self._stats["rx_garbage"] += 1
            return
        node, cmd = p.split_id(msg.arbitration_id)
        i = self._by_id.get(node)
        if msg.is_extended_id or i is None or msg.is_remote_frame:
            self._stats["rx_foreign"] += 1  # someone else's traffic on a shared bus
            return
        n = self._nodes[i]
        try:
            if cmd == p.HEARTBEAT:
                hb = p.decode_heartbeat(msg.data)
                if hb.axis_error and hb.axis_error != n.axis_error:
                    # a new error: ask why the axis disarmed (named in the fault)
                    n.err_asked = time.monotonic()
                    self._send_frame(p.encode_request(n.node_id, p.GET_ERROR))
                n.axis_error, n.axis_state = hb.axis_error, hb.axis_state
                n.procedure_result, n.trajectory_done = hb.procedure_result, hb.trajectory_done
                n.hb_time = time.monotonic()
            elif cmd == p.GET_ENCODER_ESTIMATES:
                n.pos_rev, n.vel_rev_s = p.decode_encoder_estimates(msg.data)
                n.enc_time = time.monotonic()
            elif cmd in _PAIR_FIELDS:
                a, b = p.decode_float_pair(cmd, msg.data)
                fa, fb = _PAIR_FIELDS[cmd]
                setattr(n, fa, a)
                setattr(n, fb, b)
            elif cmd == p.GET_ERROR:
                n.active_errors, n.disarm_reason = p.decode_error(msg.data)
                n.err_time = time.monotonic()
            elif cmd == p.GET_VERSION:
                n.version = p.decode_version(msg.data)
            elif cmd == p.ADDRESS:
                _, n.serial_number = p.decode_address(msg.data)
            elif cmd == p.TXSDO:
                endpoint, raw = p.decode_txsdo(msg.data)
                with self._sdo_cond:
                    self._sdo_answers[(n.node_id, endpoint)] = raw
                    self._sdo_cond.notify_all()
            else:
                self._stats["rx_foreign"] += 1
                return
            self._stats["rx_frames"] += 1
        except p.CanFrameError as exc:
            self._stats["rx_garbage"] += 1
            log.debug("CAN drive: garbage frame from node %d: %s", node, exc)

    def _supervise(self) -> None:
        backoff = self.can_config.reopen_backoff_s
        while not self._stop.wait(0.02):
            rx = self._rx_thread
            if not self._bus_broken.is_set() and rx is not None and not rx.is_alive():
                self._bus_error("receive thread died")
            if not self._bus_broken.is_set():
                continue
            attempt = 0
            while not self._stop.is_set():
                attempt += 1
                old, self._bus = self._bus, None
                if rx is not None and rx is not threading.current_thread():
                    rx.join(timeout=0.5)
                if old is not None:
                    try:
                        old.shutdown()
                    except Exception:
                        log.debug("CAN drive: shutdown of the broken bus failed", exc_info=True)
                self._bus_status = f"reopening (attempt {attempt}): {self._bus_fault}"
                if self._stop.wait(backoff):
                    return
                try:
                    self._open_bus()
                except Exception as exc:
                    log.warning("CAN drive: bus reopen %d failed: %s", attempt, exc)
                    backoff = min(backoff * 2, self.can_config.reopen_backoff_max_s)
                    continue
                self._stats["bus_reopens"] += 1
                log.info("CAN drive: bus reopened after %d attempt(s)", attempt)
                if not self._engaged:
                    # The stop sent while the bus was down may never have left: say it again,
                    # or an ODrive would hold its last torque until its own watchdog trips.
                    self._apply(0.0, 0.0)
                    self._send_all(lambda n: p.encode_set_axis_state(n, p.AxisState.IDLE))
                backoff = self.can_config.reopen_backoff_s
                break

    # transmit side ----------------------------------------------------------------------
    def _tx_loop(self) -> None:
        cc = self.can_config
        period = cc.setpoint_period_s
        next_telemetry = time.monotonic() + cc.telemetry_period_s
        while True:
            with self._tx_lock:
                stop_at = self._stop_at
            wait = period if stop_at is None else min(period, stop_at - time.monotonic())
            self._tx_wake.wait(max(wait, 0.0))
            self._tx_wake.clear()
            sent_setpoint = False
            with self._tx_lock:
                if self._stop_at is not None and time.monotonic() >= self._stop_at:
                    # the command is about to time out: zero torque now, so it is on the
                    # bus within command_timeout_s; the base watchdog idles the axes after
                    self._setpoint, self._stop_at = (0.0, 0.0), None
                    self._stats["setpoint_expired"] += 1
                    if not self._txq or self._txq[-1] is not None:
                        self._txq.append(None)
            while True:
                with self._tx_lock:
                    if not self._txq:
                        break
                    item = self._txq.popleft()
                    sp = self._setpoint
                if item is None:
                    self._send_setpoint(sp)
                    sent_setpoint = True
                else:
                    self._transmit(item)
            if self._stop.is_set():
                return
            now = time.monotonic()
            if (
                not sent_setpoint
                and ((self._engaged and self._connected) or self._engaging)
                and now - self._last_setpoint_tx >= period * 0.9
            ):
                with self._tx_lock:
                    sp = self._setpoint
                self._send_setpoint(sp)
            elif (
                not sent_setpoint
                and self._idle_feed_s is not None
                and self._connected
                and now - self._last_setpoint_tx >= self._idle_feed_s
            ):
                with self._tx_lock:
                    sp = self._setpoint  # zero while idle
                self._send_setpoint(sp)
            if cc.telemetry_period_s > 0 and now >= next_telemetry and self._connected:
                next_telemetry = now + cc.telemetry_period_s
                for n in self._nodes:
                    for cmd in TELEMETRY:
                        self._transmit(p.encode_request(n.node_id, cmd))

    def _send_setpoint(self, sp: tuple[float, float]) -> None:
        self._last_setpoint_tx = time.monotonic()
        for n, t in zip(self._nodes, sp, strict=True):
            self._transmit(p.encode_set_input_torque(n.node_id, t))

    def _transmit(self, msg: can.Message) -> bool:
        bus = self._bus
        if bus is None or self._bus_broken.is_set():
            self._stats["tx_dropped"] += 1
            return False
        deadline = time.monotonic() + self.can_config.tx_retry_s
        while True:
            try:
                bus.send(msg, timeout=self.can_config.tx_retry_s or None)
            except can.CanOperationError as exc:
                if exc.error_code == errno.ENOBUFS and time.monotonic() < deadline:
                    self._stats["tx_retries"] += 1
                    time.sleep(0.0005)
                    continue
                if exc.error_code == errno.ENOBUFS:
                    self._stats["tx_dropped"] += 1  # full queue: counted, never fatal
                    return False
                self._stats["tx_errors"] += 1
                self._bus_error(f"send failed: {exc}")
                return False
            except (can.CanError, OSError) as exc:
                self._stats["tx_errors"] += 1
                self._bus_error(f"send failed: {exc}")
                return False
            self._stats["tx_frames"] += 1
            return True


def load_endpoints(path: str, versions: list[p.Version | None]) -> dict[str, tuple[int, str]]:
    """Endpoint name -> (id, type) from ODrive's ``flat_endpoints.json`` at ``path``.

    The ids are specific to one firmware version (and board): the file's
    ``fw_version`` must be the firmware the axes reported, or writing an id could
    change some other setting.
    """
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
        fw = str(doc.get("fw_version", ""))
        endpoints = doc["endpoints"]
        out = {str(k): (int(v["id"]), str(v["type"])) for k, v in endpoints.items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ConfigError(f"can.flat_endpoints {path}: not a flat_endpoints.json ({exc})") from exc
    found = {".".join(map(str, v.fw)) for v in versions if v is not None}
    if found != {fw}:
        raise ConfigError(
            f"can.flat_endpoints {path} is for firmware {fw or '(none given)'}, the ODrives "
            f"run {', '.join(sorted(found))}: endpoint ids differ between versions"
        )
    for name in ("axis0.config.watchdog_timeout", "axis0.config.enable_watchdog"):
        if name not in out:
            raise ConfigError(f"can.flat_endpoints {path} has no endpoint {name}")
    return out
