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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import StrataConfig, load_config, load_toml, merge_config
from controller.learning import load
from controller.run import run_stack
from controller.sim import SimSession
from controller.task import TARGET_POSES, far_start, save_targets
from hal.coerce import deep_merge
from hal.errors import ConfigError, StrataError

log = logging.getLogger(__name__)


#: wall seconds the hal waits for a tick's command in the demo, and the learner's vision timeout
LOCKSTEP_TIMEOUT_S = 3.0
VISION_TIMEOUT_S = 6.0


@dataclass
class Budget:
    """Robot time of every phase, s, and the learner's settings for that scale."""

    name: str
    explore_s: list[float]  # explore0, explore1, ... (the last value repeats upward)
    task_s: float = 90.0
    build_s: float = 1.0  # a build phase's lockstep time after the build (zero torques)
    max_passes: int = 5
    #: learner settings over the library's defaults (which are the measured settings
    #: every budget runs with, docs/demo.md), under a user's file: none for the three
    learning: dict[str, Any] = field(default_factory=dict)

    def explore(self, level: int) -> float:
        return self.explore_s[min(level, len(self.explore_s) - 1)]


#: default: about 30 min of simulated motion, <= 10 min wall on 2 cores (bench/demo.py)
BUDGETS: dict[str, Budget] = {
    "small": Budget("small", [240.0, 180.0, 120.0], task_s=60.0, max_passes=2),
    "default": Budget("default", [720.0, 540.0, 360.0, 240.0], task_s=90.0, max_passes=3),
    "paper": Budget("paper", [3600.0, 2100.0, 1200.0, 600.0], task_s=120.0, max_passes=5),
}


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

    def _run(self) -> None:
        pos = 0
        while not self.stop.wait(0.5):
            try:
                with self.path.open("rb") as f:
                    f.seek(pos)
                    chunk = f.read()
                    pos += len(chunk)
            except OSError:
                continue
            for line in chunk.decode(errors="replace").splitlines():
                if " learner: " in line and (
                    "build" in line or "placed" in line or "reached" in line
                ):
                    sys.stderr.write("    " + line.split(" learner: ", 1)[1] + "\n")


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


def run_demo(
    out: str | Path,
    *,
    seed: int = 0,
    budget: str | Budget = "default",
    config_file: str | None = None,
    overrides: Mapping[str, Any] | None = None,
    progress: bool = True,
    report: bool = True,
) -> DemoResult:
    """Run the whole experiment into ``out``; returns what happened (and the report's path)."""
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
    plan_s = sum(b.explore(k) for k in range(4)) + b.task_s
    _say(
        f"strata demo: seed {seed}, budget {b.name} (~{plan_s / 60:.0f} min of robot time planned), "
        f"out {outd}",
        progress,
    )

    # 1. targets, as the vision reads them at each target pose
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
        f"[targets] {', '.join(t.name for t in targets)} recorded in {phases[-1].wall_s:.1f} s",
        progress,
    )

    k = [0]

    def phase(name: str, seconds: float, args: list[str]) -> PhaseRecord:
        k[0] += 1
        pcfg = copy.deepcopy(cfg)
        pcfg.seed = pcfg.learning.seed = seed * 100 + k[0]
        rec = outd / f"{name}.mcap"
        logs = outd / "logs" / name
        _say(
            f"[{name}] {seconds:g} s of robot time ({round(seconds / cfg.hal.period_s)} ticks)",
            progress,
        )
        with _Tail(logs / "learner.log", progress):
            res = run_stack(
                pcfg,
                seconds=seconds,
                record=rec,
                controller="learner",
                controller_args=args,
                log_dir=logs,
                progress=progress,
            )
        pr = PhaseRecord(
            name,
            seconds,
            res.wall_s,
            res.ticks,
            res.ticks / max(res.wall_s, 1e-9),
            str(rec.relative_to(outd)),
            res.ok,
        )
        phases.append(pr)
        _say(
            f"[{name}] {res.ticks} ticks in {res.wall_s:.1f} s wall ({pr.ticks_per_s:.0f} ticks/s); "
            f"total so far {time.monotonic() - t_all:.0f} s",
            progress,
        )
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
        b.explore(0),
        ["--mode", "explore", "--level", "0", "--data-out", str(outd / "data0.npz"), *common],
    )
    counts: list[int] = []
    complete = False
    level = 0
    max_layers = cfg.learning.upper.max_layers
    while True:
        phase(
            f"build{level}",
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
        _say(f"[build{level}] modules per layer: {counts}", progress)
        if counts[-1] <= 1:
            complete = counts[-1] == 1
            break
        if level + 1 >= max_layers:
            break
        level += 1
        phase(
            f"explore{level}",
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
        )
        tr_path = outd / f"data{level}.npz"
        with np.load(tr_path) as z:
            if z["dt"].shape[0] == 0:
                _say(f"[explore{level}] gathered no transitions: stopping the climb", progress)
                break

    # 4. the paper's task: far from the goal, facing away; target "front"
    rng = np.random.default_rng(seed)
    start = far_start(rng, *field_lw, goal_xy=goal_xy)
    phase(
        "task",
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
    meta = {
        "seed": seed,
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
        result.report = make_report(outd)
        _say(f"[report] {result.report} (total {time.monotonic() - t_all:.0f} s)", progress)
    return result
