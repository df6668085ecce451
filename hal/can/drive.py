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
from hal.errors import DriveError, DriveTimeoutError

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
    enc_time: float | None = None
    pos_rev: float = 0.0
    vel_rev_s: float = 0.0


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
            }
        )
        # Setpoint (motor N m) and the ordered queue the tx loop drains; None in the
        # queue means "send the current setpoint here".
        self._tx_lock = threading.Lock()
        self._tx_wake = threading.Event()
        self._txq: collections.deque[can.Message | None] = collections.deque()
        self._setpoint = (0.0, 0.0)
        self._last_setpoint_tx = 0.0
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
            self._send_all(p.encode_clear_errors)
            self._configure_and_engage()
            self._wait(
                lambda: all(self._fresh_closed_loop()),
                cc.startup_timeout_s,
                lambda: "axes did not enter closed loop: " + self._axis_summary(),
            )
        except BaseException:
            self._shutdown_threads()
            raise
        self._engaged = True  # start-up enters closed loop; the base class tracks it from here
        log.info("CAN drive ready on %s/%s, nodes %s", cc.interface, cc.channel, list(cc.node_ids))

    def _close(self) -> None:
        # The base class queued zero torque then idle; let the tx loop send them first.
        self._wait_tx_drained(0.5)
        self._shutdown_threads()
        self._bus_status = "closed"

    def _apply(self, left_nm: float, right_nm: float) -> None:
        k = self._motor_per_wheel
        with self._tx_lock:
            # "+ 0.0" turns -0.0 into 0.0, so a zero command is the same bytes on both wheels.
            self._setpoint = (left_nm * k[0] + 0.0, right_nm * k[1] + 0.0)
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
                return f"no heartbeat from {self._name(i)} for {age} (limit {limit:.2f} s)"
        for i, n in enumerate(self._nodes):
            if n.enc_time is None or now - n.enc_time > cc.encoder_timeout_s:
                age = "ever" if n.enc_time is None else f"{now - n.enc_time:.2f} s"
                return f"no encoder estimates from {self._name(i)} for {age}"
        for i, n in enumerate(self._nodes):
            if n.axis_error:
                return f"{self._name(i)} axis error {p.describe_error(n.axis_error)}"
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
        self._wait(
            lambda: all(n.hb_time is not None and n.hb_time > t0 for n in self._nodes),
            cc.heartbeat_period_s * 2.5,
            None,
        )

    def _read_state(self) -> tuple[WheelSample, WheelSample]:
        out = []
        for i, n in enumerate(self._nodes):
            k = self.can_config.direction[i] * TWO_PI / self.can_config.gear_ratio
            out.append(WheelSample(n.pos_rev * k + 0.0, n.vel_rev_s * k + 0.0, self._applied[i]))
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
        """Per wheel: node id, heartbeat age s, axis state name, decoded error."""
        now = time.monotonic()
        return [
            {
                "wheel": self._name(i),
                "node_id": n.node_id,
                "heartbeat_age_s": None if n.hb_time is None else now - n.hb_time,
                "axis_state": p.describe_state(n.axis_state),
                "axis_error": p.describe_error(n.axis_error),
            }
            for i, n in enumerate(self._nodes)
        ]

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
        return "; ".join(
            f"{r['wheel']}: {r['axis_state']}, {r['axis_error']}" for r in self.axis_report()
        )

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
                n.axis_error, n.axis_state = hb.axis_error, hb.axis_state
                n.hb_time = time.monotonic()
            elif cmd == p.GET_ENCODER_ESTIMATES:
                n.pos_rev, n.vel_rev_s = p.decode_encoder_estimates(msg.data)
                n.enc_time = time.monotonic()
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
        period = self.can_config.setpoint_period_s
        while True:
            self._tx_wake.wait(period)
            self._tx_wake.clear()
            sent_setpoint = False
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
                and self._engaged
                and self._connected
                and now - self._last_setpoint_tx >= period * 0.9
            ):
                with self._tx_lock:
                    sp = self._setpoint
                self._send_setpoint(sp)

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
