"""Episodes of the task with the layered strategy and its baselines, in-process.

Every episode runs on :class:`controller.sim.SimSession` (:func:`controller.sim.run_episode`): the simulator and
the vision in one process, no bus, but the same hardware backend, the same
segmentation and the same command scaling as the peers. ``SimSession.place``
restores the world's start state before every episode, so an episode depends only
on its start pose and its strategy: episodes can run in any order, in any number of
worker processes, and give the same results.

Strategies (all on the same hierarchy file):

- ``layered``: :class:`TaskStrategy` over every layer (paper 2.2.5);
- ``bottom``: the same strategy limited to the bottom layer (``max_level=0``): the
  bottom module nearest the target (of several at the target's nodes, the leader and
  its finishers, :class:`TaskStrategy`) runs whatever its Q;
- ``flat``: a flat continuous-Q learner (:class:`FlatQ`) for this one target,
  learned from the same transitions as the hierarchy's bottom layer, its goal the
  target's node those transitions reach most.
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import statistics
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import StrataConfig
from controller.hold import HoldLaw
from controller.learning import FlatQ, Hierarchy, TaskStrategy, load
from controller.learning.config import LayerConfig
from controller.learning.contrib import State
from controller.learning.errors import LearningError
from controller.learning.transitions import Transitions
from controller.sim import SimSession, run_episode
from controller.task import DEFAULT_TOL, Features, Target, far_start, reached
from hal.errors import ConfigError

log = logging.getLogger(__name__)

STRATEGIES = ("layered", "bottom", "flat")
#: keep every PATH_EVERY-th tick's (x, y) of a path (for the figures)
PATH_EVERY = 5
#: the per-tick mode of a tick the hold law drove (others: the layer chosen, -1: none)
HOLD = -2


@dataclass(frozen=True)
class Job:
    """One episode: a strategy toward a target from start number ``index``."""

    target: str
    strategy: str
    index: int
    start: tuple[float, float, float]  # x, y (m), yaw (rad), field frame


@dataclass
class EpisodeRecord:
    """What one episode gave (times in robot seconds)."""

    target: str
    strategy: str
    index: int
    start: tuple[float, float, float]
    distance_m: float  # from the start to the goal's centre
    success: bool  # reached and held (hold_s; 0: the one-tick test)
    time_s: float  # the episode's length: to the end of the hold, or max_s
    ticks: int
    max_level: int  # the highest layer that had an active module during the episode (-1: none)
    level_ticks: list[int] = field(
        default_factory=list
    )  # ticks on which each layer was the chosen one
    path: list[tuple[float, float]] = field(default_factory=list)  # every PATH_EVERY-th tick, m
    reached: bool = False  # the old one-tick test held at some observation
    reach_time_s: float | None = None  # its first observation, s
    held_s: float = 0.0  # the longest unbroken span within the tolerance, s
    hold_ticks: int = 0  # ticks the hold law drove
    # the robot's distance from the goal's centre at the end (ground truth) and the
    # target pose's: the cameras see the goal's centroid, so this is what they resolve
    end_goal_distance_m: float = math.nan
    target_goal_distance_m: float = math.nan
    end_target_distance_m: float = math.nan  # from the target pose itself
    # who drove, in order: [first s, last s, layer] runs (-1: no decision, -2: hold law)
    level_spans: list[list[float]] = field(default_factory=list)
    switches: int = 0  # changes of the chosen layer (the hold law's ticks left out)

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["start"] = list(self.start)
        d["path"] = [[round(x, 3), round(y, 3)] for x, y in self.path]
        return d

    def level_time_s(self) -> dict[str, float]:
        """Seconds each layer held control ("hold": the hold law, "none": no decision)."""
        out: dict[str, float] = {}
        for a, b, lv in self.level_spans:
            key = "hold" if lv == HOLD else "none" if lv < 0 else str(int(lv))
            out[key] = out.get(key, 0.0) + (b - a)
        return out


def spans(modes: list[int], period_s: float) -> tuple[list[list[float]], int]:
    """Runs of one mode as [first s, end s, mode] (end: the tick after the run's last),
    and how often the chosen layer changed (hold-law ticks skipped)."""
    out: list[list[float]] = []
    for k, m in enumerate(modes):
        if out and out[-1][2] == m:
            out[-1][1] = (k + 1) * period_s
        else:
            out.append([k * period_s, (k + 1) * period_s, m])
    levels = [m for m in modes if m != HOLD]
    switches = sum(1 for a, b in zip(levels, levels[1:], strict=False) if a != b)
    return [[round(a, 4), round(b, 4), int(m)] for a, b, m in out], switches


def target_state(h: Hierarchy, target: Target) -> State:
    """The bottom-layer state of a recorded target (the goal must be visible there)."""
    b = h.cfg.bottom
    s = b.state(target.features.views())
    if s is None:
        raise ConfigError(f"target {target.name!r}: no camera sees the goal at {target.pose}")
    return s


def flat_for(
    h: Hierarchy,
    ts: State,
    lc: LayerConfig | None = None,
    tr: Transitions | None = None,
    goal: int | None = None,
) -> FlatQ:
    """The flat baseline for target state ``ts``, learned from the bottom layer's transitions
    (or ``tr``, e.g. a part of them) with the bottom layer's settings (or ``lc``), its goal
    the target's node most of them end at (or ``goal``, one of the target's nodes)."""
    if tr is None:
        if not h.data or len(h.data[0]) == 0:
            raise ConfigError(
                "the hierarchy file holds no bottom-layer transitions: the flat baseline "
                "cannot be learned from the same experience"
            )
        tr = h.data[0]
    flat = FlatQ(
        ts,
        h.n_bottom_states,
        h.n_bottom_actions,
        lc or h.cfg.layer(0),
        goal=FlatQ.best_goal(ts, tr, h.n_bottom_goal_states) if goal is None else goal,
    )
    flat.learn(tr)
    return flat


class _StrategyPolicy:
    """A SimSession policy around a :class:`TaskStrategy`, remembering the layers it used."""

    def __init__(
        self,
        h: Hierarchy,
        ts: State,
        max_level: int | None,
        theta_q: float | None,
        commit_steps: int = 0,
    ) -> None:
        self.h = h
        self.s = TaskStrategy(
            h, ts, theta_q=theta_q, max_level=max_level, commit_steps=commit_steps
        )
        self.level_ticks = [0] * len(h.layers)
        self.max_level = -1
        self.last_level = -1  # the layer chosen at the last call (-1: none)

    def __call__(self, feats: Features, tick: int) -> tuple[float, float]:
        b = self.h.cfg.bottom
        d = self.s.decide(b.state(feats.views()))
        self.last_level = -1 if d.chosen_level is None else d.chosen_level
        if d.chosen_level is not None:
            self.level_ticks[d.chosen_level] += 1
        active = [lv for lv, mid in enumerate(d.active()) if mid is not None]
        if active:
            self.max_level = max(self.max_level, max(active))
        return d.torques


class _FlatPolicy:
    def __init__(self, h: Hierarchy, flat: FlatQ) -> None:
        self.h, self.flat = h, flat
        self.level_ticks = [0]
        self.max_level = -1
        self.last_level = -1

    def __call__(self, feats: Features, tick: int) -> tuple[float, float]:
        b = self.h.cfg.bottom
        s = b.state(feats.views())
        self.last_level = -1 if s is None else 0
        if s is None:  # nothing seen: the flat learner has no state, so no torque
            return 0.0, 0.0
        self.level_ticks[0] += 1
        self.max_level = 0
        return self.flat.torques(s)


class _Holding:
    """A policy that, from the first observation within the target's tolerance on,
    lets the hold law drive (:class:`controller.hold.HoldLaw`), the wrapped policy
    where the law cannot (a re-approach). ``modes``: per tick, the layer the wrapped
    policy chose (-1: none) or :data:`HOLD`."""

    def __init__(
        self,
        inner: _StrategyPolicy | _FlatPolicy,
        target: Target,
        tol: float,
        period_s: float,
        kind: str,
    ) -> None:
        self.inner, self.target, self.tol = inner, target, tol
        self.law = HoldLaw(target.features, period_s, kind, tol)
        self.reached = False
        self.modes: list[int] = []

    def __call__(self, feats: Features, tick: int) -> tuple[float, float]:
        if not self.reached and reached(feats, self.target.features, self.tol):
            self.reached = True
        if self.reached:
            t = self.law.torques(feats)
            if t is not None:
                self.modes.append(HOLD)
                return t
        t = self.inner(feats, tick)
        self.modes.append(self.inner.last_level)
        return t


class EpisodeRunner:
    """Runs jobs on one SimSession with one loaded hierarchy. Use as a context manager."""

    def __init__(
        self,
        cfg: StrataConfig,
        hierarchy: str | Path | Hierarchy,
        *,
        max_s: float,
        theta_q: float | None = None,
        tol: float = DEFAULT_TOL,
        hold_s: float | None = None,
        hold: str | None = None,
        fit_missing: bool = False,
    ) -> None:
        self.h = load(hierarchy) if not isinstance(hierarchy, Hierarchy) else hierarchy
        if fit_missing:  # the strategy fits a module for each target node without one
            self.h.cfg.strategy.fit_missing = True
        self.cfg, self.max_s, self.theta_q, self.tol = cfg, float(max_s), theta_q, float(tol)
        self.hold_s = cfg.task.hold_s if hold_s is None else float(hold_s)
        self.hold = cfg.task.hold if hold is None else hold
        self.sim = SimSession(cfg)
        self._targets: dict[str, Target] = {}
        self._flat: dict[str, FlatQ] = {}

    def __enter__(self) -> EpisodeRunner:
        self.sim.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.sim.__exit__(*exc)

    def target(self, name: str) -> Target:
        if name not in self._targets:
            self._targets[name] = self.sim.record_target(name)
        return self._targets[name]

    def policy(self, target: str, strategy: str) -> _StrategyPolicy | _FlatPolicy:
        ts = target_state(self.h, self.target(target))
        commit = self.cfg.task.commit_steps(self.sim.period_s)
        if strategy == "layered":
            return _StrategyPolicy(self.h, ts, None, self.theta_q, commit)
        if strategy == "bottom":
            return _StrategyPolicy(self.h, ts, 0, self.theta_q, commit)
        if strategy == "flat":
            if target not in self._flat:
                self._flat[target] = flat_for(self.h, ts)
            return _FlatPolicy(self.h, self._flat[target])
        raise ConfigError(f"unknown strategy {strategy!r}; known: {', '.join(STRATEGIES)}")

    def run(self, job: Job, policy: _StrategyPolicy | _FlatPolicy | None = None) -> EpisodeRecord:
        """One episode of ``job`` (with ``policy`` instead of the job's strategy's, if given)."""
        pol = policy or self.policy(job.target, job.strategy)
        tg = self.target(job.target)
        drive = _Holding(pol, tg, self.tol, self.sim.period_s, self.hold)
        try:
            res = run_episode(
                self.sim,
                drive,
                max_ticks=round(self.max_s / self.sim.period_s),
                target=tg,
                tol=self.tol,
                start=job.start,
                track_path=True,
                hold_s=self.hold_s,
            )
        except LearningError as exc:
            raise ConfigError(f"episode {job}: the learner failed: {exc}") from None
        gx, gy = self.sim.goal_xy()
        ex, ey, _ = self.sim.pose()
        tp = tg.pose or (math.nan, math.nan, math.nan)
        lspans, switches = spans(drive.modes, self.sim.period_s)
        return EpisodeRecord(
            job.target,
            job.strategy,
            job.index,
            job.start,
            math.hypot(job.start[0] - gx, job.start[1] - gy),
            res.success,
            res.time_s,
            res.ticks,
            pol.max_level,
            list(pol.level_ticks),
            res.path[::PATH_EVERY] + res.path[-1:],
            reached=res.reached,
            reach_time_s=res.reach_time_s,
            held_s=res.held_s,
            hold_ticks=drive.modes.count(HOLD),
            end_goal_distance_m=math.hypot(ex - gx, ey - gy),
            target_goal_distance_m=math.hypot(tp[0] - gx, tp[1] - gy),
            end_target_distance_m=math.hypot(ex - tp[0], ey - tp[1]),
            level_spans=lspans,
            switches=switches,
        )


def make_starts(
    n: int,
    seed: int,
    field_lw: tuple[float, float],
    goal_xy: tuple[float, float],
    min_distance_m: float = 5.0,
) -> list[tuple[float, float, float]]:
    """``n`` seeded far, facing-away starts (:func:`controller.task.far_start`)."""
    if n < 1:
        raise ConfigError(f"need at least one start, got {n}")
    rng = np.random.default_rng(seed)
    return [
        far_start(rng, *field_lw, min_distance_m=min_distance_m, goal_xy=goal_xy) for _ in range(n)
    ]


# -- running many jobs, serially or in worker processes ----------------------------------
_worker: EpisodeRunner | None = None


def _init_worker(
    cfg: StrataConfig,
    hierarchy: str,
    max_s: float,
    theta_q: float | None,
    tol: float,
    hold_s: float | None,
    fit_missing: bool = False,
) -> None:
    global _worker
    logging.getLogger("controller.learning.layer").setLevel(logging.ERROR)
    _worker = _runner(cfg, hierarchy, max_s, theta_q, tol, hold_s, fit_missing).__enter__()


def _runner(
    cfg: StrataConfig,
    hierarchy: str | Path,
    max_s: float,
    theta_q: float | None,
    tol: float,
    hold_s: float | None,
    fit_missing: bool,
) -> EpisodeRunner:
    """The one runner of :func:`run_jobs`, in this process or in a worker's."""
    return EpisodeRunner(
        cfg,
        hierarchy,
        max_s=max_s,
        theta_q=theta_q,
        tol=tol,
        hold_s=hold_s,
        fit_missing=fit_missing,
    )


def _work(job: Job) -> EpisodeRecord:
    assert _worker is not None
    return _worker.run(job)


def run_jobs(
    cfg: StrataConfig,
    hierarchy: str | Path,
    jobs: list[Job],
    *,
    max_s: float,
    theta_q: float | None = None,
    tol: float = DEFAULT_TOL,
    workers: int = 1,
    on_done: Callable[[int], None] | None = None,
    hold_s: float | None = None,
    fit_missing: bool = False,
) -> list[EpisodeRecord]:
    """Run ``jobs``; results in the order of ``jobs`` whatever ``workers`` is.

    ``workers`` > 1 runs that many processes, each with its own SimSession and its own
    copy of the hierarchy. ``on_done(k)`` is called after each finished episode.
    ``hold_s``: the hold a success needs (None: the config's ``task.hold_s``).
    ``fit_missing``: the strategy fits modules for target nodes without one
    (``[learning.strategy] fit_missing``, whatever the hierarchy file says).
    """
    out: list[EpisodeRecord] = []

    def consume(it: Iterator[EpisodeRecord]) -> None:
        for rec in it:
            out.append(rec)
            if on_done is not None:
                on_done(len(out))

    init = (cfg, str(hierarchy), max_s, theta_q, tol, hold_s, fit_missing)
    if workers <= 1:
        with _runner(*init) as runner:
            consume(runner.run(j) for j in jobs)
        return out
    # spawn: each worker starts its own PyBullet instead of inheriting this process's state
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers, _init_worker, init) as pool:
        consume(pool.imap(_work, jobs, chunksize=1))
    return out


def summarize(records: list[EpisodeRecord]) -> dict[str, Any]:
    """Of one group of episodes: the success rate (reached and held) with its Wilson 95 %
    interval (fractions), the old one-tick rate (``reached``) beside it, time to reach
    (over the successes: its first observation within the tolerance) and to the end of
    the hold, time held, each layer's share of control, and the end distance from the
    goal's centre against the target's (over the successes)."""
    from controller.evaluation.stats import wilson

    ok = [r for r in records if r.success]
    reach = [r for r in records if r.reached]
    n = len(records)
    rt = [r.reach_time_s for r in ok if r.reach_time_s is not None]
    dd = [abs(r.end_goal_distance_m - r.target_goal_distance_m) for r in ok]
    lt: dict[str, float] = {}
    for r in records:
        for k, v in r.level_time_s().items():
            lt[k] = lt.get(k, 0.0) + v / n
    return {
        "n": n,
        "successes": len(ok),
        "success_rate": len(ok) / n if n else math.nan,
        "success_ci95": list(wilson(len(ok), n)),
        "reached": len(reach),
        "reached_rate": len(reach) / n if n else math.nan,
        "reached_ci95": list(wilson(len(reach), n)),
        "time_mean_s": statistics.fmean(rt) if rt else None,
        "time_median_s": statistics.median(rt) if rt else None,
        "held_time_median_s": statistics.median([r.time_s for r in ok]) if ok else None,
        "held_s_median": statistics.median([r.held_s for r in reach]) if reach else None,
        "goal_distance_error_median_m": statistics.median(dd) if dd else None,
        "goal_distance_error_max_m": max(dd) if dd else None,
        "within_0_3_m": sum(d <= 0.3 for d in dd),
        "level_time_mean_s": {k: round(v, 3) for k, v in sorted(lt.items())},
        "switches_median": statistics.median([r.switches for r in records]) if records else None,
    }
