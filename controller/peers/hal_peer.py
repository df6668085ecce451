"""The hardware peer: publishes the cameras, wheel state (and the simulator's ground
truth) every control period, applies the wheel commands it receives.

In lockstep (the simulator) tick k goes: read both cameras and publish them with
sequence number k, publish wheel state, pose and clock, wait until the command
answering tick k arrives (or ``lockstep_timeout_s``: then the drive's own command
timeout has stopped the wheels), apply it, advance the world one period. So a run is
the same however fast the peers are. On a real robot the loop runs on the wall clock
and commands are applied the moment they arrive.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from typing import Any

from controller import messages
from controller.bus import BusOptions, Node
from hal.errors import DriveError
from hal.hardware import SimControls
from hal.registry import open_hardware

log = logging.getLogger(__name__)


class _Lockstep:
    """The command slot of the current tick, filled from the bus thread."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.tick = 0
        self.command: Any = None


class WallClockGate:
    """Which wheel commands a wall-clock hal (a real robot) applies, by their tick.

    Commands are applied the moment they arrive, so without a check a frozen
    controller's backlog (after SIGCONT it answers every queued vision message at
    once), a replayed or a duplicated command would drive the wheels again on torques
    decided long ago. A command is applied only if it answers a tick no older than
    ``max_age_ticks`` (the drive's command timeout in ticks: older is what the
    watchdog would already have stopped), not from the future, and newer than the
    last one applied. Returns the drop reason, or None to apply.
    """

    def __init__(self, max_age_ticks: int) -> None:
        self.max_age_ticks = max(1, int(max_age_ticks))
        self.last_applied: int | None = None
        self._lock = threading.Lock()

    def admit(self, cmd_tick: int, current_tick: int) -> str | None:
        with self._lock:
            if cmd_tick > current_tick:
                return "future"
            if cmd_tick < current_tick - self.max_age_ticks:
                return "stale"
            if self.last_applied is not None and cmd_tick <= self.last_applied:
                return "duplicate" if cmd_tick == self.last_applied else "stale"
            self.last_applied = cmd_tick
            return None


def run(
    cfg: dict[str, Any],
    bus: BusOptions,
    *,
    ticks: int | None = None,
    wait_for: list[str] | None = None,
) -> int:
    robot = cfg["robot"]["id"]
    hal_cfg = cfg["hal"]
    hw = open_hardware(hal_cfg["backend"], cfg, cfg["seed"])
    node = Node("hal", robot, bus)
    node.install_signal_handlers()
    slot = _Lockstep()
    drive_lock = threading.Lock()
    with node, hw:
        drive = hw.drive
        assert drive is not None
        limit = drive.config.torque_limit_nm
        img_pubs = {name: node.publisher(f"camera/{name}/image") for name in hw.cameras}
        state_pub = node.publisher("wheels/state")
        pose_pub = node.publisher("sim/pose")
        clock_pub = node.publisher("clock")

        def apply(cmd: Any) -> None:
            with drive_lock:
                try:
                    drive.apply(cmd.left * limit, cmd.right * limit)
                except DriveError as exc:  # fault: refused, reported on wheels/state
                    node._drop("wheels/command", "drive_refused", str(exc))

        gate = WallClockGate(math.ceil(drive.config.command_timeout_s / hw.period_s))

        def on_command(cmd: Any, seq: int, stamp_ns: int) -> None:
            if not hw.lockstep:
                reason = gate.admit(int(cmd.tick), hw.tick)
                if reason is None:
                    apply(cmd)
                else:
                    node._drop("wheels/command", reason, f"tick {cmd.tick} at tick {hw.tick}")
                return
            with slot.cond:
                if cmd.tick == slot.tick and slot.command is None:
                    slot.command = cmd
                    slot.cond.notify_all()
                elif cmd.tick == slot.tick:
                    node._drop("wheels/command", "duplicate", f"tick {cmd.tick}")
                elif cmd.tick < slot.tick:
                    node._drop("wheels/command", "stale", f"tick {cmd.tick} < {slot.tick}")
                else:
                    node._drop("wheels/command", "future", f"tick {cmd.tick} > {slot.tick}")

        def on_rearm(query: Any) -> None:
            """``strata rearm``: clear the drive's faults without restarting anything."""
            with drive_lock:
                try:
                    drive.rearm()
                    error = ""
                except Exception as exc:  # reported to the caller, the peer runs on
                    error = str(exc)
            reply = {"health": drive.health.value, "fault": drive.fault_reason, "error": error}
            log.warning("hal: rearm requested: %s", reply)
            query.reply(query.key_expr, json.dumps(reply))

        place_requests: list[tuple[Any, dict[str, Any]]] = []
        place_lock = threading.Lock()

        def on_place(query: Any) -> None:
            """``sim/place``: {"x", "y", "yaw" (m, rad), optional "ball": [x, y]}; done
            at the next tick boundary, answered then (the simulator only)."""
            try:
                req = json.loads(query.payload.to_bytes()) if query.payload is not None else {}
                pose = {k: float(req[k]) for k in ("x", "y", "yaw")}
                if "ball" in req:
                    pose["ball"] = [float(v) for v in req["ball"]]
            except (ValueError, KeyError, TypeError) as exc:
                query.reply(query.key_expr, json.dumps({"error": f"bad place request: {exc}"}))
                return
            if not isinstance(hw, SimControls):
                query.reply(query.key_expr, json.dumps({"error": "this hardware cannot be placed"}))
                return
            with place_lock:
                place_requests.append((query, pose))

        def do_places() -> None:
            with place_lock:
                todo = list(place_requests)
                place_requests.clear()
            for query, pose in todo:
                try:
                    assert isinstance(hw, SimControls)  # on_place queues no other
                    drive.stop()
                    hw.place_robot(pose["x"], pose["y"], pose["yaw"])
                    if "ball" in pose:
                        hw.place_ball(*pose["ball"])
                    answer = {"ok": True, "tick": hw.tick}
                except Exception as exc:  # e.g. a pose outside the field: say so, run on
                    answer = {"error": str(exc)}
                query.reply(query.key_expr, json.dumps(answer))

        node.subscribe("wheels/command", on_command)
        node.queryable("wheels/rearm", on_rearm)
        node.queryable("sim/place", on_place)
        node.announce()
        if wait_for:
            missing = node.wait_for_peers(wait_for, hal_cfg["ready_timeout_s"])
            if node.stop.is_set():
                return 130
            if missing:
                log.error(
                    "hal: peers %s did not come up within %.0f s; not starting",
                    sorted(missing),
                    hal_cfg["ready_timeout_s"],
                )
                return 2
            time.sleep(0.2)  # let their subscriptions reach this session too
        log.info(
            "hal: running %s ticks of %.1f ms (%s)",
            ticks if ticks is not None else "unlimited",
            hw.period_s * 1e3,
            "lockstep" if hw.lockstep else "wall clock",
        )
        period_ns = round(hw.period_s * 1e9)
        timeout = float(hal_cfg["lockstep_timeout_s"])
        waits_timed_out = 0
        applied = 0
        t0 = time.monotonic()
        while not node.stop.is_set() and (ticks is None or hw.tick < ticks):
            if place_requests:
                do_places()
            k = hw.tick
            with slot.cond:
                slot.tick, slot.command = k, None
            for name, cam in hw.cameras.items():
                frame = cam.read()
                img_pubs[name].put(
                    messages.image_message(frame.image, frame.stamp_ns, name),
                    seq=k,
                    stamp_ns=frame.stamp_ns,
                )
            now = time.time_ns()
            st = drive.state()
            state_pub.put(
                _state_message(k, st, limit, drive.command_age_s), seq=k, stamp_ns=st.stamp_ns
            )
            gt = hw.ground_truth()
            if gt is not None:
                pose_pub.put(_pose_message(k, hw.sim_time_ns, gt), seq=k, stamp_ns=now)
            clock_pub.put(
                messages.Clock(
                    tick=k,
                    sim_time_ns=hw.sim_time_ns,
                    period_ns=period_ns,
                    stamp_ns=now,
                    lockstep=hw.lockstep,
                ),
                seq=k,
                stamp_ns=now,
            )
            if hw.lockstep:
                with slot.cond:
                    if slot.command is None:
                        slot.cond.wait_for(
                            lambda: slot.command is not None or node.stop.is_set(), timeout=timeout
                        )
                    cmd = slot.command
                if cmd is not None:
                    apply(cmd)
                    applied += 1
                else:
                    waits_timed_out += 1
                    drive.expire_command()  # no command this tick: the timeout action runs
            hw.advance()
        elapsed = time.monotonic() - t0
        drive.stop()
        node.report.update(
            ticks=hw.tick,
            ticks_without_command=waits_timed_out,
            commands_applied=applied,
            wall_s=round(elapsed, 3),
            drive=drive.stats,
        )
        log.info(
            "hal: %d ticks in %.1f s (%.1f ticks/s); %d ticks without a command; drops %s",
            hw.tick,
            elapsed,
            hw.tick / max(elapsed, 1e-9),
            waits_timed_out,
            node.drop_summary(),
        )
    return 0


def _state_message(tick: int, st: Any, limit: float, age_s: float | None) -> Any:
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
    return m


def _pose_message(tick: int, sim_time_ns: int, gt: dict[str, Any]) -> Any:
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
