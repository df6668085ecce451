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

The class is built in layers, one file per role: :mod:`hal.can.axis` (what each axis
last said), :mod:`hal.can.link` (the three threads and the frames), :mod:`hal.can.service`
(report, limits, SDO, calibration, the ODrive's watchdog) and this module (start-up,
the WheelDrive hooks, health).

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
import logging
import math
import threading
import time
from collections.abc import Callable

import can

from hal.can import protocol as p
from hal.can.axis import WHEELS, AxisNode
from hal.can.config import CanDriveConfig  # the [can] table; re-exported here
from hal.can.link import ERROR_READ_S, IDLE_FEED_S
from hal.can.service import AxisService, load_endpoints
from hal.drive import DriveConfig, WheelSample
from hal.errors import DriveError, DriveTimeoutError

__all__ = ["WHEELS", "CanDriveConfig", "CanWheelDrive", "load_endpoints"]

log = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi


class CanWheelDrive(AxisService):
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
        self._nodes = [AxisNode(n) for n in cc.node_ids]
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

    def estop(self) -> None:
        """Send CANSimple Estop to both axes (they latch ESTOP_REQUESTED and idle) and
        fault the drive; :meth:`rearm` clears it."""
        self._send_all(p.encode_estop)
        self.fault("emergency stop requested")

    @property
    def motor_setpoint_nm(self) -> tuple[float, float]:
        """The torque setpoint the tx loop sends, N m at each motor."""
        with self._tx_lock:
            return self._setpoint

    def wheel_speeds_m_s(self) -> tuple[float, float]:
        """Ground speed of each wheel, m/s (positive forward)."""
        left, right = self._read_state()
        r = self.can_config.wheel_radius_m
        return left.velocity_rad_s * r, right.velocity_rad_s * r

    def _fresh_closed_loop(self) -> list[bool]:
        return [n.axis_state == p.AxisState.CLOSED_LOOP_CONTROL for n in self._nodes]

    def _configure_and_engage(self) -> None:
        self._send_all(
            lambda n: p.encode_set_controller_mode(
                n, p.ControlMode.TORQUE_CONTROL, p.InputMode.PASSTHROUGH
            )
        )
        self._apply(0.0, 0.0)  # a zero setpoint before the axes go live
        self._send_all(lambda n: p.encode_set_axis_state(n, p.AxisState.CLOSED_LOOP_CONTROL))
