"""A running Strata stack whose peers a test can kill, freeze and restart.

The peers are the real ones (``strata node NAME`` processes, a real PyBullet world)
on a loopback mesh, as ``strata run`` starts them. The test process joins the mesh
as one more peer, the *probe*: it hears the clock, the wheel commands and the wheel
state as they happen (wall arrival time included), so a fault can be injected at a
chosen tick and its effect timed. The hal waits for the probe before its first tick.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from controller import messages
from controller.bus import BusOptions, Node, free_port, loopback_endpoint, parse_exit_reports
from controller.config import load_config
from controller.run import PeerProcess, mesh, peer_env, spawn_peer, stop_peer

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Seen:
    """A message the probe heard: decoded payload, envelope seq, wall arrival (ns)."""

    msg: Any
    seq: int
    arrived_ns: int


class Probe:
    """The test's own peer: records clock, wheels/command and wheels/state."""

    TOPICS = ("clock", "wheels/command", "wheels/state")

    def __init__(self, robot: str, bus: BusOptions) -> None:
        self.node = Node("probe", robot, bus)
        self.seen: dict[str, list[Seen]] = {t: [] for t in self.TOPICS}
        self.last_tick = -1
        self._lock = threading.Lock()

    def open(self) -> None:
        self.node.open()
        for topic in self.TOPICS:
            self.node.subscribe(topic, self._recorder(topic))
        self.node.announce()

    def _recorder(self, topic: str) -> Callable[[Any, int, int], None]:
        def on(msg: Any, seq: int, _stamp: int) -> None:
            with self._lock:
                self.seen[topic].append(Seen(msg, seq, time.time_ns()))
                if topic == "clock":
                    self.last_tick = max(self.last_tick, int(msg.tick))

        return on

    def snapshot(self, topic: str) -> list[Seen]:
        with self._lock:
            return list(self.seen[topic])

    def close(self) -> None:
        self.node.close()


class FaultStack:
    """hal + vision + explorer (+ recorder) for ``ticks`` ticks, plus the probe.

    ``start`` returns once the processes are spawned; the hal starts ticking when all
    peers and the probe are up. ``finish`` waits for the hal's last tick, then stops
    the others with SIGINT (their exit reports land in their logs).
    """

    def __init__(
        self,
        tmp: Path,
        ticks: int,
        *,
        seed: int = 0,
        record: bool = True,
        cfg: dict[str, Any] | None = None,
        controller: str = "explorer",
        controller_args: list[str] | None = None,
    ) -> None:
        self.tmp = tmp
        self.ticks = ticks
        self.cfg = cfg or load_config(seed=seed)
        self.period_s = float(self.cfg.hal.period_s)
        self.robot = self.cfg.robot.id
        self.controller = controller
        self.controller_args = controller_args or []
        self.names = ["vision", controller, *(["recorder"] if record else [])]
        self.buses = mesh(["hal", *self.names, "probe"])
        self.record = tmp / "run.mcap" if record else None
        self.peers: dict[str, PeerProcess] = {}
        self.retired: list[PeerProcess] = []  # killed or replaced, logs kept
        self.probe = Probe(self.robot, self.buses["probe"])
        self.run_config = tmp / "run-config.json"
        self.codes: dict[str, int | None] = {}
        self.started = 0.0

    # -- life cycle -----------------------------------------------------------------
    def start(self) -> FaultStack:
        import json

        self.run_config.write_text(json.dumps(self.cfg.to_dict()))
        self.probe.open()
        for n in self.names:
            extra = ["--out", str(self.record)] if n == "recorder" and self.record else []
            if n == self.controller:
                extra = list(self.controller_args)
            self.peers[n] = spawn_peer(
                n, self.run_config, self.buses[n], self.tmp / f"{n}.log", extra
            )
        self.peers["hal"] = spawn_peer(
            "hal",
            self.run_config,
            self.buses["hal"],
            self.tmp / "hal.log",
            ["--ticks", str(self.ticks), "--wait-for", ",".join([*self.names, "probe"])],
        )
        self.started = time.monotonic()
        return self

    def wait_tick(self, tick: int, timeout_s: float = 60.0) -> int:
        """Block until the probe has heard clock ``tick``; returns the latest tick."""
        deadline = time.monotonic() + timeout_s
        while self.probe.last_tick < tick:
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"tick {tick} not reached in {timeout_s} s; at {self.probe.last_tick}\n"
                    + self.peers["hal"].tail()
                )
            if self.peers["hal"].proc.poll() is not None:
                raise RuntimeError(
                    f"hal exited ({self.peers['hal'].proc.returncode}) before tick {tick}\n"
                    + self.peers["hal"].tail()
                )
            time.sleep(0.002)
        return self.probe.last_tick

    def signal(self, name: str, sig: signal.Signals) -> int:
        """Send ``sig`` to a peer; returns ``time.time_ns()`` just before it was sent."""
        t = time.time_ns()
        self.peers[name].proc.send_signal(sig)
        if sig == signal.SIGKILL:
            self.peers[name].proc.wait(timeout=10)
        return t

    def respawn(self, name: str, extra: list[str] | None = None) -> PeerProcess:
        """Start a new ``name`` peer on a fresh port that connects to every live peer
        (the dead one's port is left alone). The old process must have exited."""
        old = self.peers[name]
        assert old.proc.poll() is not None, f"{name} is still running"
        self.retired.append(old)
        live = [
            self.buses[n].listen[0]
            for n, p in self.peers.items()
            if n != name and p.proc.poll() is None
        ] + self.buses["probe"].listen
        bus = BusOptions([loopback_endpoint(free_port())], live)
        k = sum(1 for p in self.retired if p.name == name) + 1
        p = spawn_peer(name, self.run_config, bus, self.tmp / f"{name}-{k}.log", extra)
        self.peers[name] = p
        return p

    def finish(self, timeout_s: float = 60.0) -> dict[str, int | None]:
        """Wait for the hal's last tick, stop the others (controller first, recorder
        last), close the probe. Returns exit codes (None: the peer had been killed)."""
        try:
            self.codes["hal"] = self.peers["hal"].proc.wait(timeout=timeout_s)
            time.sleep(0.3)  # the last messages reach the recorder
            for n in (self.controller, "vision", "recorder"):
                if n in self.peers:
                    self.codes[n] = stop_peer(self.peers[n])
        finally:
            self.kill_all()
            self.probe.close()
        for p in self.retired:
            self.codes.setdefault(f"{p.name} (replaced)", p.proc.returncode)
        return self.codes

    def kill_all(self) -> None:
        for p in [*self.peers.values(), *self.retired]:
            if p.proc.poll() is None:
                p.proc.kill()  # SIGKILL also ends a stopped process
                p.proc.wait()

    # -- reading the results --------------------------------------------------------
    def report(self, name: str) -> dict[str, Any]:
        """The exit report of the (current) ``name`` peer; AssertionError if none."""
        reps = parse_exit_reports(self.peers[name].log_path.read_text(errors="replace"))
        assert reps, f"{name} wrote no exit report:\n{self.peers[name].tail()}"
        return reps[-1]


def read_log(
    path: Path, topics: tuple[str, ...] | None = None, robot: str = "r0", skip_bad: bool = False
) -> dict[str, list[tuple[int, int, Any]]]:
    """topic -> [(mcap sequence, log_time ns, decoded message)] in file order, for
    ``robot``'s ``topics`` (default all). ``skip_bad``: leave out what does not decode
    (a fuzzed log holds the hostile payloads too)."""
    out: dict[str, list[tuple[int, int, Any]]] = {}
    with path.open("rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages(log_time_order=False):
            parsed = messages.split_key(channel.topic)
            if parsed is None or parsed[0] != robot or (topics and parsed[1] not in topics):
                continue
            try:
                decoded = messages.decode(parsed[1], msg.data)
            except messages.MessageError:
                if not skip_bad:
                    raise
                continue
            out.setdefault(parsed[1], []).append((msg.sequence, msg.log_time, decoded))
    return out


def is_stopped(state: Any) -> bool:
    """Stopped by the drive: zero torque and the axes out of closed loop. A commanded
    (0, 0), one of the explorer's nine actions, is zero torque but still engaged."""
    return state.left.torque_nm == 0.0 and state.right.torque_nm == 0.0 and not state.engaged


@dataclass
class StopLatency:
    """From the commanding peer's last command to the first wheel state stopped by the drive (zero torque, not engaged)."""

    last_command_tick: int
    zero_state_tick: int
    wall_ms: float  # zero state's stamp - last command's stamp (both time.time_ns())
    after_fault_ms: float  # zero state's stamp - the moment the signal was sent
    sim_ms: float  # (zero_state_tick - last_command_tick) control periods

    def row(self) -> str:
        return (
            f"last command tick {self.last_command_tick}, first stopped state tick "
            f"{self.zero_state_tick}: {self.wall_ms:.0f} ms wall after the last command "
            f"({self.after_fault_ms:.0f} ms after the signal), {self.sim_ms:.1f} ms sim time"
        )


def stop_latency(
    commands: list[Any],
    states: list[Any],
    fault_ns: int,
    period_s: float,
    quiet_ns: int,
) -> StopLatency:
    """``commands`` / ``states``: decoded WheelCommand / WheelState messages (any order).
    The last command is the newest one stamped before ``quiet_ns``, when the peer came
    back (its restart, its SIGCONT): a signal lands some time after ``fault_ns`` (taken
    just before it is sent), and the peer can stamp and send one more command meanwhile."""
    before = [c for c in commands if c.stamp_ns < quiet_ns]
    assert before, "no command before the fault"
    last = max(before, key=lambda c: c.tick)
    zero = min(
        (s for s in states if s.tick > last.tick and is_stopped(s)),
        key=lambda s: s.tick,
        default=None,
    )
    assert zero is not None, f"no stopped wheel state after tick {last.tick}"
    return StopLatency(
        int(last.tick),
        int(zero.tick),
        (zero.stamp_ns - last.stamp_ns) / 1e6,
        (zero.stamp_ns - fault_ns) / 1e6,
        (zero.tick - last.tick) * period_s * 1e3,
    )


def strata_cli(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run ``strata ARGS`` (``python -m controller``) from this checkout."""
    return subprocess.run(
        [sys.executable, "-m", "controller", *args],
        capture_output=True,
        text=True,
        env=peer_env(),
        cwd=ROOT,
        timeout=timeout_s,
    )
