"""The sweep's two units of work, pure functions of their inputs.

- :func:`train_task` (:class:`TrainSpec`: strata config, seed, exploration seconds
  per layer, learner settings, passes) -> the hierarchy file's bytes and the training
  report: :func:`controller.training.simulator.train_sim` in this process;
- :func:`episode_task` (:class:`EpisodeSpec`: strata config, hierarchy, start,
  target, strategy, episode length) -> one episode's record:
  :class:`controller.evaluation.runner.EpisodeRunner` (one episode of
  :func:`controller.sim.run_episode`).

Nothing else goes in: the simulator is seeded from the spec, an episode starts from
the world's restored start state (:meth:`SimSession.place`), so the same spec gives
the same output on any process, in any order. The only outputs that vary are the wall
times, under keys named ``wall_s`` (and ``cpu_s``, this process's CPU seconds). Each spec's :meth:`key` is the SHA-256 of its
content and :func:`code_version` (the source of everything a task runs), the name of
its result in the cache.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import logging
import os
import tempfile
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

#: what a task's result depends on besides its inputs: these sources (relative to the
#: repository root) and the versions of the numeric packages
CODE_PATHS = (
    "hal",
    "sim_backend",
    "controller/learning",
    "controller/sim",
    "controller/training",
    "controller/evaluation/runner.py",
    "controller/vision",
    "controller/task.py",
    "controller/config.py",
    "controller/strata.toml",
    "controller/sweep/tasks.py",
)
CODE_SUFFIXES = (".py", ".toml", ".urdf", ".json", ".dbc")


@lru_cache(maxsize=1)
def code_version() -> str:
    """SHA-256 (16 hex digits) over the task code's files and numpy's / pybullet's
    versions: a change to any of them gives every task a new key."""
    import importlib.metadata as md

    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for rel in CODE_PATHS:
        p = root / rel
        files = sorted(p.rglob("*")) if p.is_dir() else [p]
        for f in files:
            if f.is_file() and f.suffix in CODE_SUFFIXES and "__pycache__" not in f.parts:
                h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes() + b"\0")
    for dist in ("numpy", "pybullet"):
        try:
            h.update(f"{dist}={md.version(dist)}".encode())
        except md.PackageNotFoundError:
            pass
    return h.hexdigest()[:16]


def content_key(kind: str, content: Any) -> str:
    blob = json.dumps(
        {"kind": kind, "code": code_version(), "content": content}, sort_keys=True, default=list
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


@dataclass(frozen=True)
class TrainSpec:
    """Train a hierarchy on the simulator. ``cfg``: the strata config (plain dict,
    its ``learning`` table the setting's); ``explore_s``: robot seconds of exploration
    for layer 0, 1, ... (the last repeats upward)."""

    cfg: dict[str, Any] = dataclasses.field(hash=False)
    seed: int = 0
    explore_s: tuple[float, ...] = (240.0,)
    max_passes: int = 3

    def content(self) -> dict[str, Any]:
        return {
            "cfg": self.cfg,
            "seed": self.seed,
            "explore_s": list(self.explore_s),
            "max_passes": self.max_passes,
        }

    def key(self) -> str:
        return content_key("train", self.content())

    def ticks(self) -> int:
        """Simulator ticks of exploration (an upper bound: training stops at one module)."""
        period = float(self.cfg["hal"]["period_s"])
        max_layers = int(self.cfg["learning"].get("upper", {}).get("max_layers", 6))
        levels = [self.explore_s[min(k, len(self.explore_s) - 1)] for k in range(max_layers)]
        # the demo's budgets build 3 (small) to 5 (default, paper) layers: count up to 5
        return round(sum(levels[: min(5, len(self.explore_s) + 1)]) / period)


def train_task(spec: TrainSpec, key: str) -> dict[str, Any]:
    """Train and return ``{"key", "code_version", "hierarchy": npz bytes, "report",
    "module_counts", "explore_s", "wall_s", "cpu_s"}``. ``key`` is ``spec.key()`` as the
    sweep's process computed it (this process's code version is returned beside it:
    the sweep checks that every worker runs the same code)."""
    from controller.config import learning_config
    from controller.learning import save
    from controller.training.simulator import train_sim

    logging.getLogger("controller.learning.layer").setLevel(logging.ERROR)
    t0, c0 = time.monotonic(), time.process_time()
    cfg = _own_cfg(spec.cfg, spec.seed)
    h, rep = train_sim(
        cfg,
        bottom_minutes=spec.explore_s[0] / 60.0,
        upper_minutes=[s / 60.0 for s in spec.explore_s[1:]] or [0.0],
        seed=spec.seed,
        lcfg=learning_config(cfg, spec.seed),
        max_passes=spec.max_passes,
    )
    with tempfile.TemporaryDirectory(prefix="strata-sweep-") as d:
        data = save(h, Path(d) / "h.npz").read_bytes()
    report = rep.to_dict()
    return {
        "key": key,
        "code_version": code_version(),
        "hierarchy": data,
        "report": report,
        "module_counts": report["module_counts"],
        "explore_s": sum(lr["explore_s"] for lr in report["layers"]),
        "wall_s": time.monotonic() - t0,
        "cpu_s": time.process_time() - c0,
    }


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: ``strategy`` toward ``target`` from ``start`` (x, y m, yaw rad) with
    the hierarchy of training ``train_key``; ``cfg`` the strata config (its seed the
    episodes' world seed)."""

    cfg: dict[str, Any] = dataclasses.field(hash=False)
    train_key: str = ""
    target: str = "front"
    strategy: str = "layered"
    index: int = 0
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_s: float = 60.0
    tol: float = 1.0 / 16

    def content(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["start"] = list(self.start)
        return d

    def key(self) -> str:
        return content_key("episode", self.content())


def _own_cfg(plain: dict[str, Any], seed: int) -> Any:
    """A checked config of the task's own (the simulator writes into its config; the
    spec's dict, part of the task's key, must stay as it came)."""
    from controller.config import StrataConfig

    return StrataConfig.from_dict({**copy.deepcopy(plain), "seed": seed})


#: this process's episode runners: (hierarchy key, config, length, tol) -> runner
_RUNNERS: dict[str, Any] = {}
_KEEP_RUNNERS = 2


def _runner(spec: EpisodeSpec, hierarchy: bytes) -> Any:
    from controller.evaluation.runner import EpisodeRunner

    rk = content_key("runner", [spec.train_key, spec.cfg, spec.max_s, spec.tol])
    if rk not in _RUNNERS:
        while len(_RUNNERS) >= _KEEP_RUNNERS:
            _RUNNERS.pop(next(iter(_RUNNERS))).__exit__(None, None, None)
        d = Path(tempfile.gettempdir()) / f"strata-sweep-{os.getpid()}"
        d.mkdir(exist_ok=True)
        path = d / f"{spec.train_key}.npz"
        path.write_bytes(hierarchy)
        logging.getLogger("controller.learning.layer").setLevel(logging.ERROR)
        cfg = _own_cfg(spec.cfg, int(spec.cfg["seed"]))
        _RUNNERS[rk] = EpisodeRunner(cfg, path, max_s=spec.max_s, tol=spec.tol).__enter__()
    return _RUNNERS[rk]


def episode_task(spec: EpisodeSpec, key: str, trained: dict[str, Any]) -> dict[str, Any]:
    """Run the episode; ``trained`` is :func:`train_task`'s result for ``spec.train_key``,
    ``key`` is ``spec.key()`` as the sweep computed it. Returns the episode record
    (:class:`EpisodeRecord` as a dict) with ``key``, ``code_version``, ``wall_s`` and
    ``cpu_s``."""
    from controller.evaluation.runner import Job

    if trained["key"] != spec.train_key:
        raise ValueError(f"episode of training {spec.train_key} given {trained['key']}")
    t0, c0 = time.monotonic(), time.process_time()
    runner = _runner(spec, trained["hierarchy"])
    rec = runner.run(Job(spec.target, spec.strategy, spec.index, spec.start)).to_dict()
    return {
        "key": key,
        "code_version": code_version(),
        **rec,
        "wall_s": time.monotonic() - t0,
        "cpu_s": time.process_time() - c0,
    }
