"""The hal peer's parts: the drive under its lock (commands, ``strata rearm``), what
one tick publishes, the simulator's ``sim/place`` requests (done at a tick boundary)
and the tick loop itself."""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any

from controller import messages
from controller.bus import Node
from controller.peers.lockstep import LockstepGate
from controller.peers.speculation import Speculator
from controller.peers.ticktrace import TickTrace
from hal.errors import DriveError
from hal.hardware import SimControls

log = logging.getLogger(__name__)

#: the drive's fault reason after ``strata stop`` (wheels/state shows it until rearm)
OPERATOR_STOP = "operator stop (strata stop); strata rearm to drive again"


class GuardedDrive:
    """The wheel drive, used from the loop and the bus threads under one lock."""

    def __init__(self, node: Node, drive: Any) -> None:
        self.node = node
        self.drive = drive
        self.limit = float(drive.config.torque_limit_nm)
        self._lock = threading.Lock()
        #: the operator's stops and rearms, in order ("stop" / "rearm"): a speculating
        #: hal (controller.peers.speculation) does those that came during a guess again
        self.op_log: list[str] = []

    @property
    def lock(self) -> threading.Lock:
        """Held by a speculating hal while it steps and renders a guess."""
        return self._lock

    @property
    def ops(self) -> int:
        """How many stops and rearms so far."""
        return len(self.op_log)

    def redo(self, op: str) -> None:
        """Do ``op`` of :attr:`op_log` again (the lock held by the caller)."""
        try:
            if op == "stop":
                self.drive.fault(OPERATOR_STOP)
            else:
                self.drive.rearm()
        except Exception:  # as the first time: reported then, the peer runs on
            log.debug("hal: redoing %s failed", op, exc_info=True)

    def apply(self, cmd: Any) -> None:
        """Apply a ``wheels/command`` (normalised torques, times the limit in N m); a
        refusal (a drive fault) is counted as a drop and shows on wheels/state."""
        with self._lock:
            try:
                self.drive.apply(cmd.left * self.limit, cmd.right * self.limit)
            except DriveError as exc:
                self.node.drop("wheels/command", "drive_refused", str(exc))

    def on_rearm(self, query: Any) -> None:
        """``strata rearm``: clear the drive's faults without restarting anything."""
        drive = self.drive
        with self._lock:
            self.op_log.append("rearm")
            try:
                drive.rearm()
                error = ""
            except Exception as exc:  # reported to the caller, the peer runs on
                error = str(exc)
        reply = {"health": drive.health.value, "fault": drive.fault_reason, "error": error}
        log.warning("hal: rearm requested: %s", reply)
        query.reply(query.key_expr, json.dumps(reply))

    def on_stop(self, query: Any, tick: int) -> None:
        """``strata stop``: zero torque now, from the bus thread (not at the next tick),
        and torque refused until ``strata rearm`` (the drive's fault state)."""
        with self._lock:
            self.op_log.append("stop")
            self.drive.fault(OPERATOR_STOP)
        reply = {"health": self.drive.health.value, "fault": self.drive.fault_reason, "tick": tick}
        log.warning("hal: operator stop at tick %d", tick)
        query.reply(query.key_expr, json.dumps(reply))


class PutThread:
    """The hal's puts, done in order by one thread of their own, so the tick loop goes
    on to the next render (or the next guess) meanwhile: PyBullet keeps the GIL while
    it renders, a put gives it up while Zenoh sends. At most one tick's puts are in
    flight (:meth:`drain` before the next tick's), so a blocked link still holds the
    loop back, as a put in the loop would. A put that fails stops the hal: the next
    :meth:`submit` raises it. ``inline``: no thread, each put done in :meth:`submit`
    (a hal that only waits after publishing gains nothing from the thread)."""

    def __init__(self, inline: bool = False) -> None:
        self.inline = inline
        self._jobs: list[tuple[Any, tuple[Any, ...]]] = []
        self._cond = threading.Condition()
        self._pending = 0
        self._closed = False
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="hal-puts", daemon=True)
        if not inline:
            self._thread.start()

    def submit(self, fn: Any, *args: Any) -> None:
        if self.inline:
            fn(*args)
            return
        if self.error is not None:
            raise RuntimeError(f"hal: a put failed: {self.error!r}") from self.error
        with self._cond:
            self._jobs.append((fn, args))
            self._pending += 1
            self._cond.notify_all()

    def drain(self, timeout_s: float | None = None) -> None:
        """Wait until every submitted put is done."""
        if self.inline:
            return
        with self._cond:
            self._cond.wait_for(lambda: self._pending == 0, timeout=timeout_s)

    def close(self) -> None:
        """Do what is queued, then end the thread."""
        if self.inline:
            return
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout=10.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: bool(self._jobs) or self._closed)
                if not self._jobs:
                    return
                fn, args = self._jobs.pop(0)
            try:
                fn(*args)
            except BaseException as exc:  # raised again by the loop's next submit
                if self.error is None:
                    self.error = exc
                    log.exception("hal: a put failed")
            with self._cond:
                self._pending -= 1
                self._cond.notify_all()


class TickPublisher:
    """Publishes tick k: each camera's frame, wheel state, the ground truth (simulator
    only) and the clock, every one with sequence number k. What is published is read
    in the calling thread (the world is not thread-safe); encoding and putting is the
    :class:`PutThread`'s, in the same order (``threaded``; else in the calling thread)."""

    def __init__(
        self,
        node: Node,
        hw: Any,
        torque_limit_nm: float,
        trace: TickTrace | None = None,
        threaded: bool = False,
    ) -> None:
        self.hw = hw
        self.trace = trace or TickTrace("hal", "")
        self.limit = torque_limit_nm
        self.period_ns = round(hw.period_s * 1e9)
        self.images = {name: node.publisher(f"camera/{name}/image") for name in hw.cameras}
        self.state = node.publisher("wheels/state")
        self.pose = node.publisher("sim/pose")
        self.clock = node.publisher("clock")
        self.puts = PutThread(inline=not threaded)

    def close(self) -> None:
        """Finish the queued puts (before the node closes)."""
        self.puts.close()

    def publish(self, k: int, frames: dict[str, Any] | None = None) -> None:
        """Publish tick ``k``; ``frames`` (camera -> frame): already read (a confirmed
        speculation), else each camera is read now."""
        hw, drive, trace, puts = self.hw, self.hw.drive, self.trace, self.puts
        puts.drain()
        for name, cam in hw.cameras.items():
            frame = cam.read() if frames is None else frames[name]
            trace.mark(k, f"{name}.rendered")
            puts.submit(self._put_image, k, name, frame)
        now = time.time_ns()
        st = drive.state()
        msg = state_message(k, st, self.limit, drive.command_age_s)
        puts.submit(self._put, self.state, msg, k, st.stamp_ns)
        gt = hw.ground_truth()
        if gt is not None:
            puts.submit(self._put, self.pose, pose_message(k, hw.sim_time_ns, gt), k, now)
        clock = messages.Clock(
            tick=k,
            sim_time_ns=hw.sim_time_ns,
            period_ns=self.period_ns,
            stamp_ns=now,
            lockstep=hw.lockstep,
        )
        puts.submit(self._put, self.clock, clock, k, now)
        puts.submit(trace.mark, k, "published")
        trace.mark(k, "queued")

    def _put_image(self, k: int, name: str, frame: Any) -> None:
        msg = messages.image_message(frame.image, frame.stamp_ns, name)
        self.images[name].put(msg, seq=k, stamp_ns=frame.stamp_ns)
        self.trace.mark(k, f"{name}.put")

    @staticmethod
    def _put(pub: Any, msg: Any, k: int, stamp_ns: int) -> None:
        pub.put(msg, seq=k, stamp_ns=stamp_ns)


class PlaceQueue:
    """``sim/place`` requests ({"x", "y", "yaw"} (m, rad), optional "ball": [x, y]),
    queued from the bus thread and done, then answered, at the next tick boundary."""

    def __init__(self, hw: Any) -> None:
        self.hw = hw
        self._todo: list[tuple[Any, dict[str, Any]]] = []
        self._lock = threading.Lock()

    def __bool__(self) -> bool:
        return bool(self._todo)

    def on_query(self, query: Any) -> None:
        try:
            req = json.loads(query.payload.to_bytes()) if query.payload is not None else {}
            pose = {k: float(req[k]) for k in ("x", "y", "yaw")}
            if "ball" in req:
                pose["ball"] = [float(v) for v in req["ball"]]
            if not isinstance(req, dict):
                raise TypeError(f"expected a JSON object, got {type(req).__name__}")
        except RecursionError:  # deeply nested JSON: json's recursion limit
            query.reply(query.key_expr, json.dumps({"error": "bad place request: too deep"}))
            return
        except (ValueError, KeyError, TypeError) as exc:
            query.reply(query.key_expr, json.dumps({"error": f"bad place request: {exc}"}))
            return
        if not isinstance(self.hw, SimControls):
            query.reply(query.key_expr, json.dumps({"error": "this hardware cannot be placed"}))
            return
        with self._lock:
            self._todo.append((query, pose))

    def run(self) -> None:
        """Do the queued requests (between ticks: the drive stopped first) and answer."""
        with self._lock:
            todo, self._todo = self._todo, []
        hw = self.hw
        for query, pose in todo:
            try:
                assert isinstance(hw, SimControls)  # on_query queues no other
                hw.drive.stop()
                hw.place_robot(pose["x"], pose["y"], pose["yaw"])
                if "ball" in pose:
                    hw.place_ball(*pose["ball"])
                answer = {"ok": True, "tick": hw.tick}
            except Exception as exc:  # e.g. a pose outside the field: say so, run on
                answer = {"error": str(exc)}
            query.reply(query.key_expr, json.dumps(answer))


def run_ticks(
    hw: Any,
    drive: GuardedDrive,
    slot: LockstepGate,
    out: TickPublisher,
    places: PlaceQueue,
    ticks: int | None,
    timeout_s: float,
    stop: threading.Event,
    spec: Speculator | None = None,
) -> tuple[int, int]:
    """Tick until ``stop`` (or ``ticks`` ticks): place requests, publish the tick, in
    lockstep wait up to ``timeout_s`` (wall) for its command and apply it (none: the
    drive's timeout action runs), advance. With ``spec`` (lockstep only) the next tick
    is stepped and rendered on a guess while the command is on its way
    (:mod:`controller.peers.speculation`). Returns (commands applied in lockstep,
    ticks without a command)."""
    applied = waits_timed_out = 0
    trace = out.trace
    frames: dict[str, Any] | None = None
    while not stop.is_set() and (ticks is None or hw.tick < ticks):
        trace.mark(hw.tick, "begin")
        if places:
            places.run()
            frames = None  # the world moved: the guess's frames are not this tick's
            if spec is not None:
                spec.invalidate()
        slot.begin(hw.tick)
        out.publish(hw.tick, frames)
        frames = None
        if hw.lockstep:
            if spec is not None and spec.ready():
                got = spec.tick(slot, timeout_s, stop)
                trace.mark(hw.tick - got.hit, "woke")
                if got.hit:
                    frames = got.frames
                    applied += 1
                    trace.mark(hw.tick - 1, "hit")
                    continue
                cmd = got.command
            else:
                cmd = slot.wait(timeout_s, stop)
                trace.mark(hw.tick, "woke")
            if spec is not None:
                spec.done_without(cmd)
            if cmd is not None:
                drive.apply(cmd)
                applied += 1
            else:
                waits_timed_out += 1
                hw.drive.expire_command()  # no command this tick: the timeout action runs
        trace.mark(hw.tick, "applied")
        hw.advance()
        trace.mark(hw.tick - 1, "stepped")
    return applied, waits_timed_out


#: the drive telemetry a backend may measure (CAN: ODrive 0.6), copied when present
TELEMETRY = ("bus_voltage_v", "bus_current_a", "motor_temp_c", "fet_temp_c", "torque_estimate_nm")


def state_message(tick: int, st: Any, limit: float, age_s: float | None) -> Any:
    """``wheels/state`` of ``tick`` from a :class:`hal.drive` state snapshot."""
    m = messages.WheelStateMsg(
        tick=tick,
        stamp_ns=st.stamp_ns,
        health=st.health.value,
        fault=st.fault,
        engaged=st.engaged,
        bus=st.bus,
        torque_limit_nm=limit,
        command_age_ms=-1.0 if age_s is None else age_s * 1e3,
        commands=st.stats.get("commands", 0),
        timeouts=st.stats.get("timeouts", 0),
        rejected=st.stats.get("rejected_nonfinite", 0) + st.stats.get("rejected_fault", 0),
    )
    for w, s in ((m.left, st.left), (m.right, st.right)):
        w.angle_rad, w.velocity_rad_s, w.torque_nm = s.angle_rad, s.velocity_rad_s, s.torque_nm
        for f in TELEMETRY:
            if getattr(s, f, None) is not None:  # unset (absent) where not measured
                setattr(w, f, getattr(s, f))
    return m


def pose_message(tick: int, sim_time_ns: int, gt: dict[str, Any]) -> Any:
    """``sim/pose`` of ``tick`` from the simulator's ground truth."""
    m = messages.SimPose(tick=tick, sim_time_ns=sim_time_ns)
    for name in ("robot", "ball", "goal"):
        p = gt.get(name) or {}
        dst = getattr(m, name)
        dst.x, dst.y, dst.yaw = (
            float(p.get("x", 0.0)),
            float(p.get("y", 0.0)),
            float(p.get("yaw", 0.0)),
        )
    return m
