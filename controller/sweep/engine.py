"""The sweep's plan, cache and execution.

:func:`build_plan` expands a :class:`~controller.sweep.config.SweepConfig` into
trainings (seed x budget x settings) and episodes (training x target x strategy x
start). :func:`run_plan` runs what the cache (:class:`Cache`, one file per task named
by its content key) does not hold yet, in this process (``client=None``) or on a Dask
``distributed.Client`` (a ``LocalCluster`` or a scheduler's address), writing each
result as it arrives: an interrupted sweep resumes where it stopped. A worker that
dies loses only its in-flight tasks: the scheduler runs them again elsewhere (a
training result it held is recomputed from its spec, which the graph keeps).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controller.sweep.config import SweepConfig, learning_table
from controller.sweep.tasks import EpisodeSpec, TrainSpec, code_version, episode_task, train_task
from hal.errors import StrataError

#: CPU seconds per simulator tick on one core (docs/sweeps.md, "Cost"), measured on
#: sweeps/small.toml (load average 8-12 on 2 cores): a training's exploration tick with
#: its share of the layer builds, 5.0 ms (41.7 CPU s over 8 400 ticks; 5.1 ms on a
#: 540 s training), an episode tick, 5.0 ms (108 CPU s over 21 600 ticks; strata
#: evaluate measured 2.8 ms of wall per tick on a quieter machine, docs/evaluation.md)
TRAIN_S_PER_TICK = 0.005
EPISODE_S_PER_TICK = 0.005
#: an episode's ticks as a share of its maximum: 0.31 on the default budget's hierarchy
#: (417 359 ticks in 750 episodes of <= 1 800, docs/evaluation.md), 0.14 on the paper's;
#: a small budget's episodes fail more and run longer, so 0.5 for an estimate
EPISODE_TICK_SHARE = 0.5


@dataclass
class Plan:
    trainings: dict[str, TrainSpec] = field(default_factory=dict)
    train_meta: dict[str, dict[str, Any]] = field(default_factory=dict)  # seed, budget, settings
    episodes: list[EpisodeSpec] = field(default_factory=list)
    starts: list[tuple[float, float, float]] = field(default_factory=list)

    def train_cost_s(self, k: str) -> float:
        return self.trainings[k].ticks() * TRAIN_S_PER_TICK

    def episode_cost_s(self, e: EpisodeSpec) -> float:
        period = float(e.cfg["hal"]["period_s"])
        return e.max_s / period * EPISODE_TICK_SHARE * EPISODE_S_PER_TICK


def _plain_cfg(base: Path | None, seed: int) -> dict[str, Any]:
    from controller.config import load_config

    cfg = load_config(base, seed=seed).to_dict()
    cfg["hal"]["backend"] = "sim"
    cfg["learning"].pop("seed", None)  # the training's seed (learning_config sets it)
    return cfg


def build_plan(sc: SweepConfig, base: Path | None = None) -> Plan:
    from controller.config import StrataConfig
    from controller.evaluation.runner import make_starts
    from controller.field import load_field
    from hal.coerce import deep_merge
    from hal.tomlconfig import read_toml

    plan = Plan()
    file_learning = read_toml(base, "base config").get("learning", {}) if base else {}
    ep = sc.episodes
    ecfg = _plain_cfg(base, ep.seed)
    geo = load_field(StrataConfig.from_dict(ecfg))
    plan.starts = make_starts(ep.starts, ep.seed, geo.size, geo.goal_xy, ep.min_distance_m)
    for sname, over in sc.settings.items():
        for bname, explore in sc.budgets.items():
            for seed in sc.sweep.seeds:
                cfg = _plain_cfg(base, seed)
                cfg["learning"] = learning_table(deep_merge(file_learning, over))
                StrataConfig.from_dict(cfg)  # checked (the setting was, with the demo's)
                spec = TrainSpec(cfg, seed, tuple(explore), sc.sweep.max_passes)
                k = spec.key()
                plan.trainings[k] = spec
                plan.train_meta[k] = {"seed": seed, "budget": bname, "settings": sname}
                for t in ep.targets:
                    for s in ep.strategies:
                        for i, p in enumerate(plan.starts):
                            plan.episodes.append(EpisodeSpec(ecfg, k, t, s, i, p, ep.max_s, ep.tol))
    return plan


class Cache:
    """``DIR/train/KEY.npz`` + ``KEY.json`` and ``DIR/episodes/KEY.json``, written
    atomically (a killed sweep leaves no half file under a key)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        for sub in ("train", "episodes"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)

    def _put(self, path: Path, data: bytes) -> None:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)

    def has_train(self, k: str) -> bool:
        return (self.root / "train" / f"{k}.json").is_file()

    def get_train(self, k: str) -> dict[str, Any]:
        d: dict[str, Any] = json.loads((self.root / "train" / f"{k}.json").read_text())
        d["hierarchy"] = (self.root / "train" / f"{k}.npz").read_bytes()
        return d

    def put_train(self, res: dict[str, Any]) -> None:
        k = res["key"]
        self._put(self.root / "train" / f"{k}.npz", res["hierarchy"])
        meta = {x: v for x, v in res.items() if x != "hierarchy"}
        self._put(self.root / "train" / f"{k}.json", json.dumps(meta).encode())

    def has_episode(self, k: str) -> bool:
        return (self.root / "episodes" / f"{k}.json").is_file()

    def get_episode(self, k: str) -> dict[str, Any]:
        d: dict[str, Any] = json.loads((self.root / "episodes" / f"{k}.json").read_text())
        return d

    def put_episode(self, res: dict[str, Any]) -> None:
        self._put(self.root / "episodes" / f"{res['key']}.json", json.dumps(res).encode())


class SweepProgress:
    """Tasks done / total and an ETA weighted by each task's estimated cost (a training
    weighs hundreds of episodes), on stderr: a line every ``every_s`` and at the end."""

    def __init__(self, total: int, weight: float, enabled: bool, every_s: float = 2.0) -> None:
        self.total, self.weight, self.enabled, self.every_s = (
            total,
            max(weight, 1e-9),
            enabled,
            every_s,
        )
        self.done, self.done_w, self.t0, self.last = 0, 0.0, time.monotonic(), 0.0
        self.counts = {"train": 0, "episode": 0}
        if enabled:
            sys.stderr.write(
                f"sweep: 0/{total} tasks, ~{weight / 60:.1f} CPU min estimated "
                "(the ETA follows from the first finished task)\n"
            )

    def add(self, kind: str, w: float) -> None:
        self.done += 1
        self.done_w += w
        self.counts[kind] += 1
        now = time.monotonic()
        if self.enabled and (now - self.last >= self.every_s or self.done == self.total):
            self.last = now
            el = now - self.t0
            eta = el * (self.weight - self.done_w) / self.done_w if self.done_w > 0 else math.nan
            sys.stderr.write(
                f"sweep: {self.done}/{self.total} tasks ({self.counts['train']} trainings, "
                f"{self.counts['episode']} episodes), {el:.0f} s, eta {max(eta, 0):.0f} s\n"
            )
            sys.stderr.flush()


@dataclass
class RunStats:
    computed_trainings: int = 0
    computed_episodes: int = 0
    cached_trainings: int = 0
    cached_episodes: int = 0
    wall_s: float = 0.0


def run_plan(
    plan: Plan,
    cache: Cache,
    *,
    client: Any = None,
    progress: bool = True,
    on_result: Callable[[str, dict[str, Any]], None] | None = None,
) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, Any]], RunStats]:
    """Run what ``cache`` lacks; returns (trainings by key, episodes by key, stats).
    ``on_result(kind, result)`` after each computed task (tests use it to kill a worker)."""
    st = RunStats()
    t0 = time.monotonic()
    trains: dict[str, dict[str, Any]] = {}
    eps: dict[str, dict[str, Any]] = {}
    todo_t = [k for k in plan.trainings if not cache.has_train(k)]
    for k in plan.trainings:
        if k not in todo_t:
            trains[k] = cache.get_train(k)
            st.cached_trainings += 1
    todo_e = []
    for e in plan.episodes:
        ek = e.key()
        if cache.has_episode(ek):
            eps[ek] = cache.get_episode(ek)
            st.cached_episodes += 1
        else:
            todo_e.append(e)
    weight = sum(plan.train_cost_s(k) for k in todo_t) + sum(plan.episode_cost_s(e) for e in todo_e)
    bar = SweepProgress(len(todo_t) + len(todo_e), weight, progress)

    code = code_version()

    def got(kind: str, res: dict[str, Any], w: float) -> None:
        if res.get("code_version") != code:
            raise StrataError(
                f"a worker runs code version {res.get('code_version')}, this sweep "
                f"{code}: install the same commit and packages on every machine (docs/sweeps.md)"
            )
        if kind == "train":
            cache.put_train(res)
            trains[res["key"]] = res
            st.computed_trainings += 1
        else:
            cache.put_episode(res)
            eps[res["key"]] = res
            st.computed_episodes += 1
        bar.add(kind, w)
        if on_result is not None:
            on_result(kind, res)

    if client is None:
        for k in todo_t:
            got("train", train_task(plan.trainings[k], k), plan.train_cost_s(k))
        for e in todo_e:
            got("episode", episode_task(e, e.key(), trains[e.train_key]), plan.episode_cost_s(e))
    else:
        _run_dask(client, plan, todo_t, todo_e, trains, got)
    st.wall_s = time.monotonic() - t0
    return trains, eps, st


def _given(res: dict[str, Any]) -> dict[str, Any]:
    """A cached training's result as a task (recomputable from the graph, unlike scatter)."""
    return res


def _run_dask(
    client: Any,
    plan: Plan,
    todo_t: list[str],
    todo_e: list[EpisodeSpec],
    trains: dict[str, dict[str, Any]],
    got: Callable[[str, dict[str, Any], float], None],
) -> None:
    from distributed import as_completed

    tfut: dict[str, Any] = {}
    kinds: dict[str, tuple[str, float]] = {}
    for k in todo_t:
        f = client.submit(train_task, plan.trainings[k], k, key=f"train-{k}", pure=False)
        tfut[k] = f
        kinds[f.key] = ("train", plan.train_cost_s(k))
    needed = {e.train_key for e in todo_e} - set(tfut)
    for k in needed:
        tfut[k] = client.submit(_given, trains[k], key=f"trained-{k}", pure=False)
    futs = list(tfut[k] for k in todo_t)
    for e in todo_e:
        ek = e.key()
        f = client.submit(episode_task, e, ek, tfut[e.train_key], key=f"episode-{ek}", pure=False)
        kinds[f.key] = ("episode", plan.episode_cost_s(e))
        futs.append(f)
    try:
        for f in as_completed(futs):
            kind, w = kinds[f.key]
            try:
                res = f.result()
            except Exception as exc:
                raise StrataError(f"a sweep task failed ({f.key}): {exc}") from None
            got(kind, res, w)
            f.release()
    finally:
        for f in tfut.values():
            f.release()


def connect(scheduler: str | None, workers: int, timeout_s: float = 10.0) -> tuple[Any, Any]:
    """A Dask client: to ``scheduler`` (``tcp://HOST:PORT``), or to a new LocalCluster of
    ``workers`` single-threaded processes. Returns (client, cluster or None). An
    unreachable scheduler is one line naming it."""
    import logging

    from distributed import Client, LocalCluster

    logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler:
        try:
            return Client(scheduler, timeout=f"{timeout_s}s"), None
        except (OSError, TimeoutError) as exc:
            raise StrataError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        except ValueError as exc:
            raise StrataError(f"bad scheduler address {scheduler!r}: {exc}") from None
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        # loopback only, a free port: the scheduler's HTTP server (health, metrics)
        # would otherwise take :8787 on every interface
        dashboard_address="127.0.0.1:0",
        host="127.0.0.1",
    )
    return Client(cluster), cluster
