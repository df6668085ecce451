"""``strata demo``: the paper's experiment from scratch on the distributed stack.

Phases, each a lockstep run of hal + vision + learner peer + recorder as separate
processes on loopback (:func:`controller.run.run_stack`), each with its own MCAP log:

1. ``targets``: the target states are recorded by placing the simulated robot at each
   named target pose and reading the vision (:class:`~controller.sim.SimSession`).
2. ``explore0``: random torques; the learner peer stores the bottom transitions.
3. ``buildL``: the learner peer builds layer L by self-distribution from the stored
   transitions before the first tick (the heavy fitting runs between lockstep phases),
   publishes every add / move / delete, saves the hierarchy. If layer L holds one module
   the hierarchy is complete; else ``explore{L+1}``: random activation of layer L's
   modules, each running its greedy policy, and build L+1 from that.
4. ``task``: start far from the goal facing away, reach the target "front" (in front
   of the goal, watching it) with the strategy of paper 2.2.5.

Then the report (:mod:`controller.demo.report`) is made from the logs. Every seed is
derived from ``--seed``: phase k runs its world and its learner with ``seed * 100 + k``.

``robots`` N > 1 (``strata demo --robots N``): each exploration phase runs N robots
for 1/N of its robot time each (the same total experience), their transitions pooled
by the one learner (:mod:`controller.fleet` for their ids and seeds: robot 0 runs the
phase's own seed); the builds and the task run one robot.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import StrataConfig, load_config, load_toml, merge_config
from controller.demo.budget import BUDGETS, Budget
from controller.fleet import check_robots
from controller.learning import load
from controller.run import run_stack
from controller.sim import SimSession
from controller.task import TARGET_POSES, far_start, save_targets
from hal.coerce import deep_merge
from hal.errors import ConfigError, StrataError

__all__ = [
    "BUDGETS",
    "Budget",
    "DemoResult",
    "PhaseRecord",
    "demo_config",
    "run_demo",
]

log = logging.getLogger(__name__)


#: wall seconds the hal waits for a tick's command in the demo, and the learner's vision timeout
LOCKSTEP_TIMEOUT_S = 3.0
VISION_TIMEOUT_S = 6.0


@dataclass
class PhaseRecord:
    name: str
    robot_s: float
    wall_s: float
    ticks: int
    ticks_per_s: float
    log: str
    ok: bool
    note: str = ""
    robots: int = 1  # robots that shared the phase's robot time (each ran robot_s / robots)


@dataclass
class DemoResult:
    out: Path
    phases: list[PhaseRecord]
    counts: list[int]
    complete: bool
    task_start: tuple[float, float, float] | None
    report: Path | None = None


def _say(msg: str, enabled: bool) -> None:
    if enabled:
        sys.stderr.write(msg + "\n")
        sys.stderr.flush()


class _Tail:
    """Echo the learner peer's log lines (build heartbeats, results) while a phase runs."""

    def __init__(self, path: Path, enabled: bool) -> None:
        self.path, self.enabled = path, enabled
        self.stop = threading.Event()
        self.t = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> _Tail:
        if self.enabled:
            self.t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        if self.enabled:
            self.t.join(2.0)

    #: the learner's lines worth a user's eye: a build's start, heartbeat and result, the
    #: task's placing and reaching (not its closing JSON summary)
    ECHO = ("building layer", "still building", " built in ", "robot placed", "reached")

    def _run(self) -> None:
        pos, rest = 0, b""
        while True:
            last = self.stop.wait(0.5)  # after stop: one more read, so no line is lost
            try:
                with self.path.open("rb") as f:
                    f.seek(pos)
                    chunk = f.read()
                    pos += len(chunk)
            except OSError:
                chunk = b""
            *lines, rest = (rest + chunk).split(b"\n")
            for raw in lines:
                line = raw.decode(errors="replace")
                said = line.split(" learner: ", 1)[-1]
                if (
                    " learner: " in line
                    and not said.startswith("{")
                    and any(k in said for k in self.ECHO)
                ):
                    sys.stderr.write("    " + said + "\n")
            if last:
                return


def _transitions(path: Path) -> int:
    with np.load(path) as z:
        return int(z["dt"].shape[0])


def demo_config(
    seed: int,
    budget: Budget,
    config_file: str | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> StrataConfig:
    """The run's merged config: the defaults, the budget's learner settings, a user's
    file, then ``overrides`` (a nested dict, :func:`controller.config.parse_overrides`),
    each merged setting by setting (a file's ``[learning.bottom_layer]`` gamma keeps
    the rest) and checked once; ``seed`` wins over all."""
    over = deep_merge({"learning": budget.learning}, load_toml(config_file) if config_file else {})
    over = deep_merge(over, overrides or {})
    over["seed"] = seed
    cfg = merge_config(load_config(seed=seed), over)
    cfg.hal.backend = "sim"
    # the hal waits while the learner builds a layer before the first tick
    cfg.hal.ready_timeout_s = max(cfg.hal.ready_timeout_s, 1800.0)
    # Reproducible from the seed: a tick must wait for its command even on a loaded
    # machine (the default 0.15 s lets the world advance without one, measured on 2
    # shared cores), and the learner's no-vision watchdog must not fire before that.
    cfg.hal.lockstep_timeout_s = max(cfg.hal.lockstep_timeout_s, LOCKSTEP_TIMEOUT_S)
    return cfg


def _refine(
    phase: Any,
    said: Any,
    b: Budget,
    outd: Path,
    common: list[str],
    counts: list[int],
    seed: int,
) -> list[int]:
    """The budget's directed passes over the built bottom layer: each runs its settled
    modules at random (``--mode refine``) and rebuilds layer 0 from all the bottom data
    so far (``data0r.npz``); returns the modules per layer after the last. Pass p draws
    its modules with seed ``seed * 100 + 50 + p``."""
    for p, seconds in enumerate(b.refine_s):
        if seconds <= 0 or counts[0] < 2:  # a single module has no others to run
            break
        tag = "" if p == 0 else f"_{p + 1}"
        pseed = seed * 100 + 50 + p
        data = outd / "data0r.npz"
        phase(
            f"refine0{tag}",
            "layer 0's modules run at random, more bottom experience",
            seconds,
            ["--mode", "refine", "--data-out", str(data), "--explore-seed", str(pseed), *common],
        )
        said(f"{_transitions(data)} bottom transitions in all")
        phase(
            f"build0r{tag}",
            f"building layer 0 from {data.name}",
            b.build_s,
            ["--mode", "build", "--build-level", "0", "--build-data", str(data), *common],
        )
        counts = [L.n_modules for L in load(outd / "hierarchy.npz").layers]
        said(f"modules per layer {counts}")
    return counts


def run_demo(
    out: str | Path,
    *,
    seed: int = 0,
    budget: str | Budget = "default",
    config_file: str | None = None,
    overrides: Mapping[str, Any] | None = None,
    progress: bool = True,
    report: bool = True,
    robots: int = 1,
) -> DemoResult:
    """Run the whole experiment into ``out``; returns what happened (and the report's
    path). ``robots``: robots sharing each exploration phase's robot time."""
    check_robots(robots)
    if isinstance(budget, str) and budget not in BUDGETS:
        raise ConfigError(f"unknown budget {budget!r}; known: {', '.join(BUDGETS)}")
    b = BUDGETS[budget] if isinstance(budget, str) else budget
    outd = Path(out)
    outd.mkdir(parents=True, exist_ok=True)
    cfg = demo_config(seed, b, config_file, overrides)
    hier = outd / "hierarchy.npz"
    if hier.exists():
        hier.unlink()  # from scratch: never build on a previous run's layers
    phases: list[PhaseRecord] = []
    t_all = time.monotonic()
    _say(
        f"strata demo: seed {seed}, budget {b.name}, out {outd}"
        + (f", {robots} robots exploring" if robots > 1 else ""),
        progress,
    )
    _say(f"planned: {b.plan()}", progress)

    # 1. targets, as the vision reads them at each target pose
    _say("[targets] the target states, read by the vision at each target pose", progress)
    t0 = time.monotonic()
    with SimSession(cfg) as s:
        targets = [s.record_target(name) for name in TARGET_POSES]
        goal_xy = s.goal_xy()
        fl = s.world.cfg.field
        field_lw = (fl.length_m, fl.width_m)
    save_targets(outd / "targets.json", targets)
    for t in targets:
        if not t.features.visible:
            raise StrataError(f"target {t.name!r}: the vision does not see the goal at {t.pose}")
    phases.append(
        PhaseRecord(
            "targets",
            0.0,
            time.monotonic() - t0,
            0,
            math.nan,
            "",
            True,
            f"{len(targets)} targets recorded",
        )
    )
    _say(
        f"[targets] done in {phases[-1].wall_s:.1f} s wall: {', '.join(t.name for t in targets)}",
        progress,
    )

    k = [0]
    done = [""]  # the finished phase's line, said with what it found

    def said(result: str) -> None:
        _say(f"{done[0]}: {result}; total {time.monotonic() - t_all:.0f} s wall", progress)

    def phase(name: str, what: str, seconds: float, args: list[str], n: int = 1) -> PhaseRecord:
        """One phase: a line saying what it does, a tick bar where ticks are the work
        (not in a build: its work is before the first tick), a line when done. ``n``
        robots share its ``seconds`` of robot time."""
        k[0] += 1
        pcfg = copy.deepcopy(cfg)
        pcfg.seed = pcfg.learning.seed = seed * 100 + k[0]
        rec = outd / f"{name}.mcap"
        logs = outd / "logs" / name
        building = name.startswith("build")
        ticks = round(seconds / n / cfg.hal.period_s)
        each = f", {n} robots x {seconds / n:g} s ({ticks} ticks each)" if n > 1 else ""
        _say(
            f"[{name}] {what}" + ("" if building else each or f", {seconds:g} s ({ticks} ticks)"),
            progress,
        )
        with _Tail(logs / "learner.log", progress):
            res = run_stack(
                pcfg,
                seconds=seconds / n,
                record=rec,
                controller="learner",
                controller_args=args,
                log_dir=logs,
                progress=progress and not building,
                robots=n,
            )
        pr = PhaseRecord(
            name,
            seconds,
            res.wall_s,
            res.ticks,
            res.ticks / max(res.wall_s, 1e-9),
            str(rec.relative_to(outd)),
            res.ok,
            robots=n,
        )
        phases.append(pr)
        if building:  # a build's few ticks at zero torque are not its work: no tick rate
            pr.ticks_per_s = math.nan
        done[0] = f"[{name}] done in {res.wall_s:.1f} s wall"
        if not res.ok:
            tail = (logs / "learner.log").read_text(errors="replace").splitlines()[-15:]
            raise StrataError(
                f"phase {name} failed ({res.exit_codes}); learner log:\n" + "\n".join(tail)
            )
        return pr

    common = [
        "--hierarchy",
        str(hier),
        "--max-passes",
        str(b.max_passes),
        "--vision-timeout",
        str(VISION_TIMEOUT_S),
        "--wait-recorder",
    ]
    phase(
        "explore0",
        "random torques, the bottom layer's experience",
        b.explore(0),
        ["--mode", "explore", "--level", "0", "--data-out", str(outd / "data0.npz"), *common],
        robots,
    )
    said(f"{_transitions(outd / 'data0.npz')} transitions")
    counts: list[int] = []
    complete = False
    level = 0
    max_layers = cfg.learning.upper.max_layers
    while True:
        phase(
            f"build{level}",
            f"building layer {level} from data{level}.npz",
            b.build_s,
            [
                "--mode",
                "build",
                "--build-level",
                str(level),
                "--build-data",
                str(outd / f"data{level}.npz"),
                *common,
            ],
        )
        h = load(hier)
        counts = [L.n_modules for L in h.layers]
        said(f"modules per layer {counts}")
        if level == 0:
            counts = _refine(phase, said, b, outd, common, counts, seed)
        if counts[-1] <= 1:
            complete = counts[-1] == 1
            break
        if level + 1 >= max_layers:
            break
        level += 1
        phase(
            f"explore{level}",
            f"layer {level - 1}'s modules activated at random, layer {level}'s experience",
            b.explore(level),
            [
                "--mode",
                "explore",
                "--level",
                str(level),
                "--data-out",
                str(outd / f"data{level}.npz"),
                *common,
            ],
            robots,
        )
        n_tr = _transitions(outd / f"data{level}.npz")
        said(f"{n_tr} transitions" + ("" if n_tr else ": none, so the climb stops here"))
        if n_tr == 0:
            break

    # 4. the paper's task: far from the goal, facing away; target "front"
    rng = np.random.default_rng(seed)
    start = far_start(rng, *field_lw, goal_xy=goal_xy)
    phase(
        "task",
        "far from the goal facing away, to the target front",
        b.task_s,
        [
            "--mode",
            "task",
            "--targets",
            str(outd / "targets.json"),
            "--target",
            "front",
            "--start=" + ",".join(f"{v:.6f}" for v in start),
            *common,
        ],
    )
    from controller.demo.report import read_events

    evs = read_events(outd / "task.mcap")
    reached = [e for e in evs if e["kind"] == "reached"]
    held = [e for e in evs if e["kind"] == "held"]
    said(
        (f"target reached at tick {reached[0]['tick']}" if reached else "target not reached")
        + (
            f", held {held[0]['detail']['hold_s']:g} s at tick {held[0]['tick']}"
            if held
            else f", not held {cfg.task.hold_s:g} s"
            if reached
            else ""
        )
    )
    robot_s = sum(p.robot_s for p in phases)
    _say(
        f"robot time run: {robot_s / 60:.1f} min, {len(counts)} layers "
        f"(the plan for {len(counts)} layers: {b.robot_s(len(counts)) / 60:.1f} min)",
        progress,
    )
    meta = {
        "seed": seed,
        **({"robots": robots} if robots > 1 else {}),
        "budget": asdict(b),
        "config": cfg.to_dict(),
        "phases": [asdict(p) for p in phases],
        "task_start": list(start),
        "goal_xy": list(goal_xy),
        "field_m": list(field_lw),
        "complete": complete,
        "wall_s": time.monotonic() - t_all,
    }
    (outd / "run.json").write_text(json.dumps(meta, indent=2, default=float))
    result = DemoResult(outd, phases, counts, complete, start)
    if report:
        from controller.demo.report import make_report

        _say("[report] reading the logs, drawing the figures", progress)
        t0 = time.monotonic()
        result.report = make_report(outd)
        done[0] = f"[report] done in {time.monotonic() - t0:.1f} s wall"
        said(str(result.report))
    return result
