"""``strata run``: start the peers as separate processes on loopback, run, stop them.

Each peer listens on its own free tcp/127.0.0.1 port and connects to every other
peer's, so they form a full mesh without multicast. The merged config (with its
seed) is written once and handed to every peer, so all of them run the same one.
The hardware peer runs a fixed number of ticks and exits; then the others are
stopped in data-flow order (controller, vision, recorder last, so it hears
everything) with SIGINT, and killed only if they do not finish in time. A Ctrl-C
(SIGINT to this process, or to the whole process group as a terminal sends it) stops
them the same way, and the result says ``interrupted``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from controller import bus as busmod
from controller.config import StrataConfig
from controller.progress import Progress

log = logging.getLogger(__name__)

PACKAGE_ROOT = Path(__file__).resolve().parent.parent


def bus_file(robot: str) -> Path:
    """Where ``strata run`` leaves its endpoints for ``strata doctor``."""
    base = Path(os.environ.get("XDG_RUNTIME_DIR") or Path.home() / ".cache") / "strata"
    return base / f"bus-{robot}.json"


@dataclass
class PeerProcess:
    name: str
    proc: subprocess.Popen[bytes]
    log_path: Path

    def tail(self, lines: int = 15) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


@dataclass
class RunResult:
    record: Path | None
    ticks: int
    wall_s: float
    exit_codes: dict[str, int] = field(default_factory=dict)
    #: the peers' logs; None when they were in a temporary folder, since removed
    log_dir: Path | None = None
    #: ticks/s between the first second and the end (start-up left out); NaN if too short
    steady_ticks_per_s: float = float("nan")

    @property
    def ok(self) -> bool:
        return all(c == 0 for c in self.exit_codes.values())

    @property
    def interrupted(self) -> bool:
        """Stopped by Ctrl-C (SIGINT); ``exit_codes["run"]`` is then 130."""
        return self.exit_codes.get("run") == 130


def peer_env() -> dict[str, str]:
    """The environment of a peer: this checkout's packages first on the path."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(PACKAGE_ROOT), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep
    )
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def spawn_peer(
    name: str,
    run_config: Path,
    bus: busmod.BusOptions,
    log_path: Path,
    extra: list[str] | None = None,
) -> PeerProcess:
    cmd = [
        sys.executable,
        "-m",
        "controller",
        "node",
        name,
        "--run-config",
        str(run_config),
        *bus.to_args(),
        *(extra or []),
    ]
    log_path.parent.mkdir(parents=True, exist_ok=True)
    fh = log_path.open("wb")
    proc = subprocess.Popen(
        cmd, stdout=fh, stderr=subprocess.STDOUT, env=peer_env(), stdin=subprocess.DEVNULL
    )
    fh.close()
    return PeerProcess(name, proc, log_path)


def mesh(names: list[str]) -> dict[str, busmod.BusOptions]:
    """Free loopback ports, one per name; each listens on its own, connects to all others."""
    ends = {n: busmod.loopback_endpoint(busmod.free_port()) for n in names}
    return {n: busmod.BusOptions([ends[n]], [e for m, e in ends.items() if m != n]) for n in names}


def stop_peer(p: PeerProcess, timeout_s: float = 10.0) -> int:
    if p.proc.poll() is None:
        p.proc.send_signal(signal.SIGINT)
        try:
            p.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            log.error("%s did not stop within %.0f s after SIGINT; killing it", p.name, timeout_s)
            p.proc.kill()
            p.proc.wait()
    return p.proc.returncode


def run_stack(
    cfg: StrataConfig,
    *,
    seconds: float,
    record: Path | None,
    controller: str = "explorer",
    log_dir: Path | None = None,
    progress: bool = True,
    controller_args: list[str] | None = None,
    extra_peers: dict[str, list[str]] | None = None,
) -> RunResult:
    """Run hal + vision + ``controller`` (+ recorder when ``record``) for ``seconds``
    of robot time. Returns when every peer has exited."""
    robot = cfg.robot.id
    ticks = max(1, round(seconds / cfg.hal.period_s))
    names = ["vision", controller, *(["recorder"] if record else []), *(extra_peers or {})]
    buses = mesh(["hal", *names, "run"])
    # without a log, the peer logs go to a temporary folder, removed unless a peer failed
    temporary = log_dir is None and record is None
    if log_dir is None:
        log_dir = (
            (record.parent / f"{record.stem}-logs")
            if record
            else Path(tempfile.mkdtemp(prefix="strata-"))
        )
    log_dir.mkdir(parents=True, exist_ok=True)
    run_config = log_dir / "run-config.json"
    run_config.write_text(json.dumps(cfg.to_dict(), indent=2))
    bf = bus_file(robot)
    try:
        bf.parent.mkdir(parents=True, exist_ok=True)
        bf.write_text(
            json.dumps(
                {
                    "robot": robot,
                    "endpoints": buses["run"].connect + buses["run"].listen,
                    "pid": os.getpid(),
                    "started": time.time(),
                    # what the recorder and the live view stamp with (strata view reads it)
                    "time_base": "robot" if cfg.hal.backend == "sim" else "wall",
                }
            )
        )
    except OSError:
        log.debug("could not write %s", bf, exc_info=True)

    peers: dict[str, PeerProcess] = {}
    extra = {controller: controller_args or [], **(extra_peers or {})}
    if record:
        extra["recorder"] = ["--out", str(record)]
    t0 = time.monotonic()
    codes: dict[str, int] = {}
    watcher = busmod.Node("run", robot, buses["run"])
    bar = Progress(ticks, "ticks", enabled=progress)
    last: dict[str, Any] = {"tick": -1, "at": 0.0}
    arrivals: list[tuple[int, float]] = []
    stall = HalStall()
    early: list[str] = []  # peers that died while the hal still ran

    def on_clock(msg: Any, seq: int, stamp: int) -> None:
        last["tick"], last["at"] = int(msg.tick), time.monotonic()
        arrivals.append((int(msg.tick), time.monotonic()))
        bar.update(int(msg.tick) + 1)

    with _ctrl_c() as interrupted:
        try:
            with watcher:
                watcher.subscribe("clock", on_clock)
                for n in names:
                    if not interrupted.is_set():
                        peers[n] = spawn_peer(
                            n, run_config, buses[n], log_dir / f"{n}.log", extra.get(n)
                        )
                if not interrupted.is_set():
                    peers["hal"] = spawn_peer(
                        "hal",
                        run_config,
                        buses["hal"],
                        log_dir / "hal.log",
                        ["--ticks", str(ticks), "--wait-for", ",".join(names)],
                    )
                while "hal" in peers and peers["hal"].proc.poll() is None:
                    stall.check(last["tick"], last["at"], time.monotonic())
                    if interrupted.wait(0.05):
                        break
                    dead = [
                        p for p in peers.values() if p.proc.poll() is not None and p.name != "hal"
                    ]
                    # a terminal's Ctrl-C reaches the peers too: one that stopped at it is
                    # no failure (the flag is set by then, or within a moment)
                    if dead and not interrupted.wait(0.2):
                        early = [p.name for p in dead]
                        for p in dead:
                            log.error(
                                "peer %s exited early (code %s):\n%s",
                                p.name,
                                p.proc.returncode,
                                p.tail(),
                            )
                        break
                if "hal" in peers:
                    codes["hal"] = stop_peer(peers["hal"])
                bar.close()
                if not interrupted.is_set():
                    time.sleep(0.5)  # let the last messages reach the recorder
                for n in [
                    controller,
                    *[x for x in names if x not in (controller, "recorder")],
                    "recorder",
                ]:
                    if n in peers:
                        # the recorder may have a long log to finish: more time before a kill
                        codes[n] = stop_peer(peers[n], 30.0 if n == "recorder" else 10.0)
        finally:
            for p in peers.values():
                if p.proc.poll() is None:
                    p.proc.kill()
                    p.proc.wait()
            with contextlib.suppress(OSError):
                bf.unlink()
    stopped = interrupted.is_set()
    if stopped:
        # stopping at a Ctrl-C: a clean exit (0), or killed by it before its handler was up
        codes = {n: (0 if c in INTERRUPTED_CODES else c) for n, c in codes.items()}
        codes["run"] = 130
    elif codes.get("hal", 0) != 0 and "hal" not in early:
        log.error("hal exited with %s:\n%s", codes["hal"], peers["hal"].tail())
    wall = time.monotonic() - t0
    res = RunResult(record, last["tick"] + 1, wall, codes, log_dir, _steady_rate(arrivals))
    if temporary and (res.ok or stopped and all(c == 0 for n, c in codes.items() if n != "run")):
        shutil.rmtree(log_dir, ignore_errors=True)
        res.log_dir = None
    return res


#: a peer's exit code when a Ctrl-C stopped it: clean, or by the signal (Python re-raises
#: SIGINT at exit: -2 from Popen, 130 from a shell) before its handler was installed
INTERRUPTED_CODES = (0, -signal.SIGINT, 128 + signal.SIGINT)


@contextlib.contextmanager
def _ctrl_c() -> Iterator[threading.Event]:
    """SIGINT sets the event instead of raising KeyboardInterrupt somewhere in the run
    (a terminal's Ctrl-C goes to the whole process group: the peers stop by themselves
    and :func:`run_stack` stops whatever is left, recorder last)."""
    ev = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield ev
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        if not ev.is_set():
            log.info("SIGINT: stopping the peers")
        ev.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield ev
    finally:
        signal.signal(signal.SIGINT, previous)


class HalStall:
    """Says so when the hal stops ticking (frozen by SIGSTOP, hung, starved) for
    ``after_s`` seconds once it has begun, and when it ticks again: the run's only sign
    of a hal that is alive but not running (the peers' watchdogs see nothing: no
    tick, no command)."""

    def __init__(self, after_s: float = 2.0) -> None:
        self.after_s = after_s
        self.reported = False
        self.reports = 0

    def check(self, tick: int, last_at: float, now: float) -> bool:
        """True while stalled; logs once per stall and once on recovery."""
        stalled = tick >= 0 and now - last_at > self.after_s
        if stalled and not self.reported:
            log.error(
                "hal has not ticked for %.1f s (last tick %d): frozen (SIGSTOP?) or hung",
                now - last_at,
                tick,
            )
            self.reported = True
            self.reports += 1
        elif not stalled and self.reported:
            log.warning("hal ticking again (tick %d)", tick)
            self.reported = False
        return stalled


def _steady_rate(arrivals: list[tuple[int, float]], skip_s: float = 1.0) -> float:
    if len(arrivals) < 2:
        return float("nan")
    t_start = arrivals[0][1] + skip_s
    steady = [a for a in arrivals if a[1] >= t_start] or arrivals
    (k0, t0), (k1, t1) = steady[0], arrivals[-1]
    return (k1 - k0) / (t1 - t0) if t1 > t0 else float("nan")
