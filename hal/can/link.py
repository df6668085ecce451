"""The bus layer of :class:`hal.can.drive.CanWheelDrive`: its threads and the frames.

* the **tx loop** is the only sender (setpoints, queued state-change frames in order,
  the idle feed, telemetry requests); a full transmit queue is retried for
  ``tx_retry_s`` and then counted as dropped, never fatal;
* the **rx loop** decodes each frame into its axis's :class:`~hal.can.axis.AxisNode`
  (and SDO answers for :mod:`hal.can.service`); malformed frames are counted;
* the **supervisor** notices a bus error or a dead rx thread and reopens the bus with
  exponential backoff.

A base class, not a component: the threads share the drive's per-axis state and its
one tx lock (the module docstring of :mod:`hal.can.drive` says why each thread exists),
so the state is declared here and set up in ``CanWheelDrive.__init__``.
"""

from __future__ import annotations

import collections
import errno
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import can

from hal.can import protocol as p
from hal.can.axis import PAIR_FIELDS, AxisNode
from hal.can.config import CanDriveConfig
from hal.drive import WheelDrive
from hal.errors import DriveTimeoutError

log = logging.getLogger("hal.can.drive")

#: while idle the zero setpoint is resent this often (s): it feeds the ODrives' own
#: watchdogs (every frame to an axis does), which firmware may trip in idle too; a
#: watchdog timeout should be well above it (can.odrive_watchdog_s >= 0.1)
IDLE_FEED_S = 0.05
#: what the tx loop asks for every telemetry_period_s
TELEMETRY = (p.GET_TEMPERATURE, p.GET_BUS_VOLTAGE_CURRENT, p.GET_TORQUES)
#: how long a fault waits for the Get_Error answer that names its disarm reason (the
#: axis with the error has disarmed itself; the other one is stopped at most this late)
ERROR_READ_S = 0.1


class CanLink(WheelDrive):
    """The threads and frame handling of the CAN drive (see the module docstring)."""

    can_config: CanDriveConfig
    _bus_factory: Callable[[], can.BusABC]
    _bus: can.BusABC | None
    _nodes: list[AxisNode]
    _by_id: dict[int, int]
    _tx_lock: threading.Lock
    _tx_wake: threading.Event
    _txq: collections.deque[can.Message | None]
    _setpoint: tuple[float, float]
    _last_setpoint_tx: float
    _stop_at: float | None
    _engaging: bool
    _idle_feed_s: float | None
    _sdo_cond: threading.Condition
    _sdo_answers: dict[tuple[int, int], bytes]
    _bus_status: str
    _bus_fault: str
    _bus_broken: threading.Event
    _stop: threading.Event
    _threads: dict[str, threading.Thread]
    _rx_thread: threading.Thread | None

    def _send_frame(self, msg: can.Message) -> None:
        with self._tx_lock:
            self._txq.append(msg)
        self._tx_wake.set()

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

    def _default_bus(self) -> can.BusABC:
        cc = self.can_config
        kwargs: dict[str, Any] = {"interface": cc.interface, "channel": cc.channel}
        if cc.interface not in ("socketcan", "virtual"):
            kwargs["bitrate"] = cc.bitrate  # socketcan's bitrate is set with `ip link`
        if cc.interface == "virtual":
            kwargs["receive_own_messages"] = False
        return can.Bus(**kwargs)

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
            elif cmd in PAIR_FIELDS:
                a, b = p.decode_float_pair(cmd, msg.data)
                fa, fb = PAIR_FIELDS[cmd]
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
