"""``strata run``: start the peers as separate processes on loopback, run, stop them.

Each peer listens on its own free tcp/127.0.0.1 port and connects to every other
peer's, so they form a full mesh without multicast. The merged config (with its
seed) is written once and handed to every peer, so all of them run the same one.
The hardware peer runs a fixed number of ticks and exits; then the others are
stopped in data-flow order (controller, vision, recorder last, so it hears
everything) with SIGINT, and killed only if they do not finish in time. A Ctrl-C
(SIGINT to this process, or to the whole process group as a terminal sends it) stops
them the same way, and the result says ``interrupted``.

Several robots (``robots`` > 1, :mod:`controller.fleet`): a hal, a vision and an
explorer per robot (``hal-r1.log`` ...), each robot with its own config file (its id
and seeds), world and lockstep; one learner and one recorder serve them all. A robot
whose own peer dies is stopped (its hal zeroes its wheels and exits) and the others
run on; the run then fails (exit 1) once they are done.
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
from controller.fleet import check_robots, robot_config, robot_ids
from controller.progress import Progress
from controller.run_parts import RobotRun, steady_rate, total_rate, write_bus_file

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
    #: ticks/s between the first second and the end (start-up left out), summed over the
    #: robots; NaN if too short
    steady_ticks_per_s: float = float("nan")
    #: robot id -> ticks it ran, its steady ticks/s, and why a lost robot was stopped
    robots: dict[str, int] = field(default_factory=dict)
    robot_ticks_per_s: dict[str, float] = field(default_factory=dict)
    lost: dict[str, str] = field(default_factory=dict)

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
    *,
    node: str | None = None,
) -> PeerProcess:
    """Start ``strata node NODE`` (``node``, default ``name``) as the process ``name``."""
    cmd = [
        sys.executable,
        "-m",
        "controller",
        "node",
        node or name,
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


#: seconds after SIGINT before a peer is killed, where 10 s is not enough on a loaded machine
STOP_GRACE_S = {"recorder": 30.0, "learner": 60.0}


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


#: peers that serve every robot of a run (one process each); the others run per robot
SHARED = ("learner", "recorder", "view")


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
    robots: int = 1,
) -> RunResult:
    """Run hal + vision + ``controller`` (+ recorder when ``record``) for ``seconds``
    of robot time. Returns when every peer has exited.

    ``robots`` > 1: a hal and a vision (and an explorer) per robot, ids and seeds from
    :mod:`controller.fleet`, each in its own lockstep; the learner, the recorder and
    the extra peers serve them all. A robot whose own peer dies is stopped (its hal
    stops its wheels and exits) and the others go on; a shared peer's death stops all.
    """
    check_robots(robots)
    ids = robot_ids(robots, cfg.robot.id)
    multi = robots > 1
    ticks = max(1, round(seconds / cfg.hal.period_s))
    shared_ctl = controller in SHARED
    shared = [
        *([controller] if shared_ctl else []),
        *(["recorder"] if record else []),
        *(extra_peers or {}),
    ]
    own = ["vision", *([] if shared_ctl else [controller])]  # started per robot, before its hal
    fleet = [RobotRun(r, i, own, multi) for i, r in enumerate(ids)]
    procs = [*shared, *(k for rb in fleet for k in rb.keys.values())]
    buses = mesh([*procs, "run"])
    # without a log, the peer logs go to a temporary folder, removed unless a peer failed
    temporary = log_dir is None and record is None
    if log_dir is None:
        log_dir = (
            (record.parent / f"{record.stem}-logs")
            if record
            else Path(tempfile.mkdtemp(prefix="strata-"))
        )
    log_dir.mkdir(parents=True, exist_ok=True)
    for rb in fleet:
        rb.config = log_dir / ("run-config.json" if rb.index == 0 else f"run-config-{rb.id}.json")
        rcfg = robot_config(cfg, rb.index, rb.id) if multi else cfg
        rb.config.write_text(json.dumps(rcfg.to_dict(), indent=2))
    run_config = fleet[0].config
    bus_files = [write_bus_file(bus_file(r), cfg, r, buses["run"]) for r in ids]

    peers: dict[str, PeerProcess] = {}
    fleet_args = ["--robots", ",".join(ids)] if multi else []
    extra = {controller: (controller_args or []), **(extra_peers or {})}
    if shared_ctl:
        extra[controller] = [*extra[controller], *fleet_args]
    if record:
        extra["recorder"] = ["--out", str(record), *fleet_args]
    t0 = time.monotonic()
    codes: dict[str, int] = {}
    watcher = busmod.Node("run", ids[0], buses["run"])
    bar = Progress(ticks * robots, "ticks", enabled=progress)
    early: list[str] = []  # peers that died while the hal still ran

    def on_clock_of(rb: RobotRun) -> Any:
        def on_clock(msg: Any, seq: int, stamp: int) -> None:
            rb.tick, rb.at = int(msg.tick), time.monotonic()
            rb.arrivals.append((rb.tick, rb.at))
            bar.update(sum(x.tick + 1 for x in fleet))

        return on_clock

    def stop_robot(rb: RobotRun, why: str) -> None:
        """A robot whose own peer died: its hal stops (and with it its wheels), then the
        rest of its peers; the other robots go on."""
        log.error(
            "robot %s lost: %s; stopping its hal (wheels stopped), the others go on", rb.id, why
        )
        rb.lost = why
        for key in [rb.keys["hal"], *(k for n, k in rb.keys.items() if n != "hal")]:
            if key in peers and key not in codes:
                # stopped by us: a clean exit, or the SIGINT before its handler was up
                c = stop_peer(peers[key])
                codes[key] = 0 if c in INTERRUPTED_CODES else c

    with _ctrl_c() as interrupted:
        try:
            with watcher:
                for rb in fleet:
                    watcher.subscribe("clock", on_clock_of(rb), robot=rb.id)
                for n in shared:
                    if not interrupted.is_set():
                        peers[n] = spawn_peer(
                            n, run_config, buses[n], log_dir / f"{n}.log", extra.get(n)
                        )
                for rb in fleet:
                    for n in own:
                        k = rb.keys[n]
                        if not interrupted.is_set():
                            peers[k] = spawn_peer(
                                k, rb.config, buses[k], log_dir / f"{k}.log", extra.get(n), node=n
                            )
                for rb in fleet:
                    # the extra peers (the live view) are robot 0's
                    waits = [*own, *(s for s in shared if rb.index == 0 or s in SHARED[:2])]
                    k = rb.keys["hal"]
                    if not interrupted.is_set():
                        peers[k] = spawn_peer(
                            k,
                            rb.config,
                            buses[k],
                            log_dir / f"{k}.log",
                            ["--ticks", str(ticks), "--wait-for", ",".join(waits)],
                            node="hal",
                        )
                while any(_running(peers, rb.keys["hal"]) for rb in fleet):
                    now = time.monotonic()
                    for rb in fleet:  # a robot done (its hal exited) is no stall
                        if _running(peers, rb.keys["hal"]):
                            rb.stall.check(rb.tick, rb.at, now)
                    if interrupted.wait(0.05):
                        break
                    running = [rb for rb in fleet if _running(peers, rb.keys["hal"])]
                    mine = {k: rb for rb in running for n, k in rb.keys.items() if n != "hal"}
                    dead = [
                        p
                        for k, p in peers.items()
                        if p.proc.poll() is not None and (k in shared or k in mine)
                    ]
                    # a terminal's Ctrl-C reaches the peers too: one that stopped at it is
                    # no failure (the flag is set by then, or within a moment)
                    if dead and not interrupted.wait(0.2):
                        for p in dead:
                            log.error(
                                "peer %s exited early (code %s):\n%s",
                                p.name,
                                p.proc.returncode,
                                p.tail(),
                            )
                        if multi and all(p.name in mine for p in dead):
                            for p in dead:
                                codes[p.name] = p.proc.returncode
                                stop_robot(mine[p.name], f"{p.name} exited ({p.proc.returncode})")
                            continue
                        early = [p.name for p in dead]
                        break
                for rb in fleet:
                    if rb.keys["hal"] in peers:
                        codes[rb.keys["hal"]] = stop_peer(peers[rb.keys["hal"]])
                bar.close()
                if not interrupted.is_set():
                    time.sleep(0.5)  # let the last messages reach the recorder
                order = [
                    *([controller] if shared_ctl else [rb.keys[controller] for rb in fleet]),
                    *(rb.keys["vision"] for rb in fleet),
                    *(x for x in shared if x not in (controller, "recorder")),
                    "recorder",
                ]
                for n in order:
                    if n in peers and n not in codes:
                        # the recorder may have a long log to finish, the learner its
                        # transitions to write (seen over 10 s at load 28): more time
                        codes[n] = stop_peer(peers[n], STOP_GRACE_S.get(n, 10.0))
        finally:
            for p in peers.values():
                if p.proc.poll() is None:
                    p.proc.kill()
                    p.proc.wait()
            for bf in bus_files:
                with contextlib.suppress(OSError):
                    bf.unlink()
    stopped = interrupted.is_set()
    if stopped:
        # stopping at a Ctrl-C: a clean exit (0), or killed by it before its handler was up
        codes = {n: (0 if c in INTERRUPTED_CODES else c) for n, c in codes.items()}
        codes["run"] = 130
    else:
        for rb in fleet:
            k = rb.keys["hal"]
            if codes.get(k, 0) != 0 and k not in early and rb.lost is None:
                log.error("%s exited with %s:\n%s", k, codes[k], peers[k].tail())
    wall = time.monotonic() - t0
    res = RunResult(
        record,
        sum(rb.tick + 1 for rb in fleet),
        wall,
        codes,
        log_dir,
        total_rate([steady_rate(rb.arrivals) for rb in fleet]),
        robots={rb.id: rb.tick + 1 for rb in fleet},
        robot_ticks_per_s={rb.id: steady_rate(rb.arrivals) for rb in fleet},
        lost={rb.id: rb.lost for rb in fleet if rb.lost is not None},
    )
    if temporary and (res.ok or stopped and all(c == 0 for n, c in codes.items() if n != "run")):
        shutil.rmtree(log_dir, ignore_errors=True)
        res.log_dir = None
    return res


def _running(peers: dict[str, PeerProcess], key: str) -> bool:
    return key in peers and peers[key].proc.poll() is None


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
