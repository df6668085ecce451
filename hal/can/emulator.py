"""An emulated two-axis ODrive on a python-can bus (normally the ``virtual`` interface).

It answers the CANSimple subset :mod:`hal.can.protocol` speaks, as firmware 0.6 does:
heartbeats (with procedure result) and encoder estimates at their rates; Get_Version,
Get_Error, Get_Temperature, Get_Bus_Voltage_Current, Get_Torques, Get_Iq, Get_Powers
and Get_Encoder_Estimates on request (RTR); Set_Axis_State / Set_Controller_Mode /
Set_Input_Torque / Set_Limits / Clear_Errors / Estop; SDO (RxSdo / TxSdo) for the
endpoints in :data:`EMULATED_ENDPOINTS` (the axis watchdog's); an axis watchdog
(closed loop without a message for ``watchdog_timeout_s`` latches
WATCHDOG_TIMER_EXPIRED and idles); a calibration sequence; and injection for tests: an
axis error, a refused closed loop, a failing calibration, silence, garbage frames.

``firmware`` sets the version it reports; one before 0.6 does not answer Get_Version
(0.5.x has no such message), as a real 0.5.6 ODrive would not.

Its watchdog latches only in closed loop (whether 0.6 firmware also checks it in idle is
not known here; the drive feeds it in idle anyway). Longer than the house's ~400 lines:
the plants and the ODrive it emulates are one model; split, each half would be read
with the other open.

What the motors do is a :class:`Plant`: :class:`MotorPlant` integrates simple motor
dynamics in wall time; :class:`ExternalPlant` only holds values that someone else (the
simulator coupling in :mod:`hal.can.hardware`) reads and writes.

Over 400 lines: one emulated ODrive, its two axes' state machines and the test
injections act on the same per-axis state under one lock.
"""

from __future__ import annotations

import collections
import logging
import random
import threading
import time
from dataclasses import dataclass
from typing import Any

import can

from hal.can import protocol as p
from hal.errors import ConfigError

log = logging.getLogger(__name__)


class Plant:
    """Motor-side physics of the axes: torques in N m at the motor, positions in
    revolutions, velocities in rev/s. Index = axis number (0, 1)."""

    def set_torque(self, axis: int, torque_nm: float) -> None:
        raise NotImplementedError

    def estimate(self, axis: int) -> tuple[float, float]:
        raise NotImplementedError

    def step(self, dt_s: float) -> None:
        """Advance by ``dt_s`` of wall time (called from the emulator's thread)."""


class MotorPlant(Plant):
    """``J dw/dt = tau - b w`` per axis (w in rad/s), integrated with explicit Euler.

    inertia_kgm2: rotor + reflected load inertia; damping_nms: viscous friction N m s/rad.
    """

    def __init__(
        self, n_axes: int = 2, inertia_kgm2: float = 2e-4, damping_nms: float = 2e-3
    ) -> None:
        if inertia_kgm2 <= 0 or damping_nms < 0:
            raise ConfigError("motor plant inertia must be > 0 and damping >= 0")
        self.j, self.b = inertia_kgm2, damping_nms
        self._lock = threading.Lock()
        self.torque = [0.0] * n_axes
        self.pos_rev = [0.0] * n_axes
        self.vel_rev_s = [0.0] * n_axes

    def set_torque(self, axis: int, torque_nm: float) -> None:
        with self._lock:
            self.torque[axis] = torque_nm

    def estimate(self, axis: int) -> tuple[float, float]:
        with self._lock:
            return self.pos_rev[axis], self.vel_rev_s[axis]

    def step(self, dt_s: float) -> None:
        two_pi = 2 * 3.141592653589793
        with self._lock:
            for i in range(len(self.torque)):
                w = self.vel_rev_s[i] * two_pi
                w += (self.torque[i] - self.b * w) / self.j * dt_s
                self.vel_rev_s[i] = w / two_pi
                self.pos_rev[i] += self.vel_rev_s[i] * dt_s


class ExternalPlant(Plant):
    """Torques out, estimates in: the owner reads :meth:`torques` and writes
    :meth:`set_estimate` (the simulator coupling)."""

    def __init__(self, n_axes: int = 2) -> None:
        self._lock = threading.Lock()
        self._torque = [0.0] * n_axes
        self._est = [(0.0, 0.0)] * n_axes

    def set_torque(self, axis: int, torque_nm: float) -> None:
        with self._lock:
            self._torque[axis] = torque_nm

    def torques(self) -> list[float]:
        with self._lock:
            return list(self._torque)

    def estimate(self, axis: int) -> tuple[float, float]:
        with self._lock:
            return self._est[axis]

    def set_estimate(self, axis: int, pos_rev: float, vel_rev_s: float) -> None:
        with self._lock:
            self._est[axis] = (pos_rev, vel_rev_s)


#: the emulator's endpoint ids (its own, not any real firmware's: on a real ODrive they
#: come from the flat_endpoints.json of its firmware) -> (id, type)
EMULATED_ENDPOINTS: dict[str, tuple[int, str]] = {
    "axis0.config.watchdog_timeout": (1001, "float"),
    "axis0.config.enable_watchdog": (1002, "bool"),
}


@dataclass
class _Axis:
    node_id: int
    state: int = p.AxisState.IDLE
    error: int = 0
    disarm_reason: int = 0
    procedure_result: int = p.ProcedureResult.SUCCESS
    refuse_result: int = 0  # != 0: closed loop is refused with this procedure result
    calibration_result: int = p.ProcedureResult.SUCCESS
    calibration_end: float = 0.0
    velocity_limit: float = 2.0  # rev/s, the firmware default
    current_limit: float = 10.0  # A, the firmware default
    watchdog_on: bool = False
    watchdog_s: float = 0.0
    fet_temp_c: float = 31.5
    motor_temp_c: float = 28.0
    bus_voltage_v: float = 24.0
    bus_current_a: float = 0.1
    applied_torque: float = 0.0
    control_mode: int = p.ControlMode.POSITION_CONTROL  # the firmware default
    input_mode: int = p.InputMode.PASSTHROUGH
    input_torque: float = 0.0
    silent: bool = False
    last_rx: float = 0.0


class EmulatedODrive:
    """Two (or more) ODrive axes answering on ``channel``.

    The emulator keeps a log of the last ``log_size`` commands it accepted,
    ``(monotonic time, node, command name, value)``, so tests can check sequences. Use as a context manager or
    call :meth:`start` / :meth:`stop`.
    """

    def __init__(
        self,
        channel: str = "strata-can",
        node_ids: tuple[int, ...] = (0, 1),
        *,
        interface: str = "virtual",
        plant: Plant | None = None,
        heartbeat_period_s: float = 0.1,
        encoder_period_s: float = 0.01,
        watchdog_timeout_s: float = 0.5,
        tick_s: float = 0.002,
        seed: int = 0,
        log_size: int = 20000,
        firmware: tuple[int, int, int] = (0, 6, 10),
        hardware: tuple[int, int, int] = (4, 4, 58),
        calibration_s: float = 0.3,
    ) -> None:
        if len(set(node_ids)) != len(node_ids):
            raise ConfigError(f"node ids must differ, got {node_ids}")
        if heartbeat_period_s <= 0 or encoder_period_s <= 0:
            raise ConfigError("heartbeat and encoder periods must be positive")
        self.channel, self.interface = channel, interface
        self.axes = [_Axis(n) for n in node_ids]
        self._by_node = {a.node_id: i for i, a in enumerate(self.axes)}
        self.plant = plant or MotorPlant(len(node_ids))
        self.heartbeat_period_s = heartbeat_period_s
        self.encoder_period_s = encoder_period_s
        self.watchdog_timeout_s = watchdog_timeout_s
        for a in self.axes:
            a.watchdog_on, a.watchdog_s = watchdog_timeout_s > 0, watchdog_timeout_s
        self.version = p.Version(2, hardware, firmware, False)
        self.calibration_s = calibration_s
        self.tick_s = tick_s
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._bus: can.BusABC | None = None
        # bounded: a long emulated run receives 200 setpoints a second
        self.log: collections.deque[tuple[float, int, str, float]] = collections.deque(
            maxlen=log_size
        )
        self.rx_count = 0
        self.rx_malformed = 0

    # -- life cycle ---------------------------------------------------------------------
    def start(self) -> EmulatedODrive:
        self._bus = can.Bus(
            interface=self.interface, channel=self.channel, receive_own_messages=False
        )
        self._stop.clear()
        now = time.monotonic()
        for a in self.axes:
            a.last_rx = now
        self._threads = [
            threading.Thread(target=self._rx_loop, name="odrive-emu-rx", daemon=True),
            threading.Thread(target=self._tx_loop, name="odrive-emu-tx", daemon=True),
        ]
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def __enter__(self) -> EmulatedODrive:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- error injection ---------------------------------------------------------------
    def inject_error(self, node_id: int, bits: int) -> None:
        """Latch axis error ``bits`` on ``node_id``; the axis disarms (idle, no torque)."""
        with self._lock:
            a = self.axes[self._by_node[node_id]]
            a.error |= int(bits)
            self._disarm(a, int(bits))

    def refuse_closed_loop(
        self, node_id: int, result: int = p.ProcedureResult.NOT_CALIBRATED, disarm: int = 0
    ) -> None:
        """Make ``node_id`` refuse closed loop with procedure result ``result`` (and
        disarm reason ``disarm``), as an uncalibrated axis does; 0 lifts it."""
        with self._lock:
            a = self.axes[self._by_node[node_id]]
            a.refuse_result, a.disarm_reason = int(result), int(disarm)

    def fail_calibration(self, node_id: int, result: int) -> None:
        """The next calibration sequence of ``node_id`` ends with procedure result
        ``result`` (e.g. PHASE_RESISTANCE_OUT_OF_RANGE) and CALIBRATION_ERROR."""
        with self._lock:
            self.axes[self._by_node[node_id]].calibration_result = int(result)

    def set_telemetry(self, node_id: int, **values: float) -> None:
        """Set what ``node_id`` reports: fet_temp_c, motor_temp_c, bus_voltage_v,
        bus_current_a."""
        with self._lock:
            a = self.axes[self._by_node[node_id]]
            for k, v in values.items():
                if k not in ("fet_temp_c", "motor_temp_c", "bus_voltage_v", "bus_current_a"):
                    raise ConfigError(f"no telemetry value {k!r}")
                setattr(a, k, float(v))

    def flat_endpoints(self) -> dict[str, Any]:
        """A ``flat_endpoints.json`` document for this emulator's firmware and ids."""
        return {
            "fw_version": ".".join(map(str, self.version.fw)),
            "hw_version": ".".join(map(str, self.version.hw)),
            "endpoints": {k: {"id": i, "type": t} for k, (i, t) in EMULATED_ENDPOINTS.items()},
        }

    def set_silent(self, node_id: int, silent: bool = True) -> None:
        """Stop (or resume) every frame ``node_id`` sends, as if its cable were cut."""
        with self._lock:
            self.axes[self._by_node[node_id]].silent = silent

    def send_garbage(self, count: int = 10) -> int:
        """Send ``count`` malformed frames with the nodes' ids: wrong lengths for known
        commands, unknown command ids, remote and extended frames. Returns how many."""
        assert self._bus is not None, "emulator not started"
        nodes = [a.node_id for a in self.axes]
        for k in range(count):
            node = self._rng.choice(nodes)
            kind = k % 4
            if kind == 0:  # a heartbeat two bytes short
                msg = can.Message(
                    arbitration_id=p.arbitration_id(node, p.HEARTBEAT),
                    data=self._rng.randbytes(3),
                    is_extended_id=False,
                )
            elif kind == 1:  # an encoder estimate of the wrong length
                msg = can.Message(
                    arbitration_id=p.arbitration_id(node, p.GET_ENCODER_ESTIMATES),
                    data=self._rng.randbytes(5),
                    is_extended_id=False,
                )
            elif kind == 2:  # an extended id that aliases our node's heartbeat
                msg = can.Message(
                    arbitration_id=p.arbitration_id(node, p.HEARTBEAT) | 0x1000000,
                    data=self._rng.randbytes(8),
                    is_extended_id=True,
                )
            else:  # an encoder estimate full of NaN
                msg = can.Message(
                    arbitration_id=p.arbitration_id(node, p.GET_ENCODER_ESTIMATES),
                    data=b"\x00\x00\xc0\x7f" * 2,
                    is_extended_id=False,
                )
            self._bus.send(msg)
        return count

    def axis(self, node_id: int) -> _Axis:
        """A snapshot of one axis (state, error, modes, input torque)."""
        with self._lock:
            a = self.axes[self._by_node[node_id]]
            return _Axis(**a.__dict__)

    def input_torques(self) -> list[float]:
        """The last Set_Input_Torque each axis received, N m at the motor (whether or not
        the axis is in closed loop)."""
        with self._lock:
            return [a.input_torque for a in self.axes]

    def publish_encoders(self) -> None:
        """Send every axis's encoder estimates now (besides the periodic ones): the
        simulator coupling calls it right after a world step."""
        with self._lock:
            frames = [
                p.encode_encoder_estimates(a.node_id, *self.plant.estimate(i))
                for i, a in enumerate(self.axes)
                if not a.silent
            ]
        for f in frames:
            self._send(f)

    def commands(self, name: str | None = None) -> list[tuple[float, int, str, float]]:
        with self._lock:
            return [e for e in self.log if name is None or e[2] == name]

    # -- internals -----------------------------------------------------------------------
    def _disarm(self, a: _Axis, reason: int = 0) -> None:
        if a.state == p.AxisState.CLOSED_LOOP_CONTROL and reason:
            a.disarm_reason = reason
        a.state = p.AxisState.IDLE
        a.input_torque = a.applied_torque = 0.0
        self.plant.set_torque(self._by_node[a.node_id], 0.0)

    def _answer(self, i: int, a: _Axis, cmd: int) -> can.Message | None:
        """The answer to a remote frame asking for ``cmd``, or None (not answered)."""
        node = a.node_id
        if cmd == p.GET_ENCODER_ESTIMATES:
            return p.encode_encoder_estimates(node, *self.plant.estimate(i))
        if cmd == p.GET_VERSION:
            return p.encode_version(node, self.version) if self.version.fw >= (0, 6, 0) else None
        if cmd == p.GET_ERROR:
            return p.encode_error(node, a.error, a.disarm_reason)
        if cmd == p.ADDRESS:
            return p.encode_address(node, 0x3066_4B50_0000 + node)
        if cmd == p.GET_TEMPERATURE:
            return p.encode_float_pair(node, cmd, a.fet_temp_c, a.motor_temp_c)
        if cmd == p.GET_BUS_VOLTAGE_CURRENT:
            return p.encode_float_pair(node, cmd, a.bus_voltage_v, a.bus_current_a)
        if cmd == p.GET_TORQUES:
            return p.encode_float_pair(node, cmd, a.input_torque, a.applied_torque)
        if cmd == p.GET_IQ:  # a torque constant of 0.1 N m / A
            return p.encode_float_pair(node, cmd, a.input_torque * 10, a.applied_torque * 10)
        if cmd == p.GET_POWERS:
            w = self.plant.estimate(i)[1] * 2 * 3.141592653589793
            mech = a.applied_torque * w
            return p.encode_float_pair(node, cmd, a.bus_voltage_v * a.bus_current_a, mech)
        return None

    def _sdo(self, a: _Axis, data: bytes) -> can.Message | None:
        op, endpoint, raw = p.decode_rxsdo(data)
        names = {i: (n, t) for n, (i, t) in EMULATED_ENDPOINTS.items()}
        if endpoint not in names:
            return None  # a real ODrive ignores ids it does not have
        name, kind = names[endpoint]
        attr = "watchdog_s" if name.endswith("watchdog_timeout") else "watchdog_on"
        if op == p.SDO_WRITE:
            value = p.sdo_value(kind, raw)
            setattr(a, attr, float(value) if kind == "float" else bool(value))
            self._note(a, f"SDO {name}", float(value))
            return None
        value = getattr(a, attr)
        return p.encode_txsdo(a.node_id, endpoint, p.sdo_bytes(kind, value))

    def _note(self, a: _Axis, name: str, value: float) -> None:
        self.log.append((time.monotonic(), a.node_id, name, value))

    def _handle(self, msg: can.Message) -> None:
        if msg.is_extended_id or msg.is_error_frame:
            return
        node, cmd = p.split_id(msg.arbitration_id)
        i = self._by_node.get(node)
        if i is None:
            return
        a = self.axes[i]
        data = bytes(msg.data)
        try:
            with self._lock:
                a.last_rx = time.monotonic()  # any frame to the axis feeds its watchdog (0.6)
                if msg.is_remote_frame:
                    answer = None if a.silent else self._answer(i, a, cmd)
                    if answer is not None:
                        self._send(answer)
                    return
                if cmd == p.SET_AXIS_STATE:
                    want = p.decode_set_axis_state(data)
                    self._note(a, "Set_Axis_State", want)
                    if want == p.AxisState.CLOSED_LOOP_CONTROL:
                        # The firmware refuses closed loop while an error is latched
                        # (or the axis is not calibrated), and says so in the heartbeat.
                        if a.refuse_result:
                            a.procedure_result = a.refuse_result
                        elif a.error:
                            a.procedure_result = p.ProcedureResult.DISARMED
                        else:
                            a.state, a.procedure_result = want, p.ProcedureResult.SUCCESS
                    elif want == p.AxisState.FULL_CALIBRATION_SEQUENCE and not a.error:
                        a.state, a.procedure_result = want, p.ProcedureResult.BUSY
                        a.calibration_end = time.monotonic() + self.calibration_s
                    elif want == p.AxisState.IDLE:
                        self._disarm(a)
                elif cmd == p.SET_LIMITS:
                    a.velocity_limit, a.current_limit = p.decode_set_limits(data)
                    self._note(a, "Set_Limits", a.velocity_limit)
                elif cmd == p.RXSDO:
                    answer = self._sdo(a, data)
                    if answer is not None:
                        self._send(answer)
                elif cmd == p.SET_CONTROLLER_MODE:
                    a.control_mode, a.input_mode = p.decode_set_controller_mode(data)
                    self._note(a, "Set_Controller_Mode", a.control_mode)
                elif cmd == p.SET_INPUT_TORQUE:
                    a.input_torque = p.decode_set_input_torque(data)
                    self._note(a, "Set_Input_Torque", a.input_torque)
                elif cmd == p.CLEAR_ERRORS:
                    self._note(a, "Clear_Errors", 0)
                    a.error = 0
                elif cmd == p.ESTOP:
                    self._note(a, "Estop", 0)
                    a.error |= p.ODriveError.ESTOP_REQUESTED
                    self._disarm(a, p.ODriveError.ESTOP_REQUESTED)
                else:
                    return
                self.rx_count += 1
                self._update_torque(i, a)
        except p.CanFrameError as exc:
            self.rx_malformed += 1
            log.debug("emulated ODrive: malformed frame: %s", exc)

    def _update_torque(self, i: int, a: _Axis) -> None:
        live = (
            a.state == p.AxisState.CLOSED_LOOP_CONTROL
            and a.control_mode == p.ControlMode.TORQUE_CONTROL
        )
        a.applied_torque = a.input_torque if live else 0.0
        self.plant.set_torque(i, a.applied_torque)

    def _send(self, msg: can.Message) -> None:
        bus = self._bus
        if bus is None:
            return
        try:
            bus.send(msg)
        except can.CanError as exc:  # the emulator must never die of a full queue
            log.debug("emulated ODrive: send failed: %s", exc)

    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            bus = self._bus
            if bus is None:
                return
            try:
                msg = bus.recv(timeout=0.05)
            except can.CanError:
                continue
            if msg is not None:
                self._handle(msg)

    def _tx_loop(self) -> None:
        last = time.monotonic()
        next_hb = last
        next_enc = last + self.encoder_period_s
        while not self._stop.wait(self.tick_s):
            now = time.monotonic()
            self.plant.step(now - last)
            last = now
            with self._lock:
                for a in self.axes:
                    if (
                        a.watchdog_on
                        and a.watchdog_s > 0
                        and a.state == p.AxisState.CLOSED_LOOP_CONTROL
                        and now - a.last_rx > a.watchdog_s
                    ):
                        a.error |= p.ODriveError.WATCHDOG_TIMER_EXPIRED
                        self._disarm(a, p.ODriveError.WATCHDOG_TIMER_EXPIRED)
                    if (
                        a.state == p.AxisState.FULL_CALIBRATION_SEQUENCE
                        and now >= a.calibration_end
                    ):
                        a.state, a.procedure_result = p.AxisState.IDLE, a.calibration_result
                        if a.calibration_result != p.ProcedureResult.SUCCESS:
                            a.error |= p.ODriveError.CALIBRATION_ERROR
                            a.disarm_reason = p.ODriveError.CALIBRATION_ERROR
                        a.calibration_result = p.ProcedureResult.SUCCESS
                frames = []
                if now >= next_enc:
                    next_enc = max(next_enc + self.encoder_period_s, now)
                    for i, a in enumerate(self.axes):
                        if not a.silent:
                            pos, vel = self.plant.estimate(i)
                            frames.append(p.encode_encoder_estimates(a.node_id, pos, vel))
                if now >= next_hb:
                    next_hb = max(next_hb + self.heartbeat_period_s, now)
                    for a in self.axes:
                        if not a.silent:
                            frames.append(
                                p.encode_heartbeat(
                                    a.node_id,
                                    p.Heartbeat(a.error, a.state, a.procedure_result, True),
                                )
                            )
            for f in frames:
                self._send(f)
