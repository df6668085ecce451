"""Learn a hierarchy in-process on the simulator, without the bus (``strata train-sim``).

For development and for the evaluation's measurements. It does what the distributed
stack does, in one process: random wheel torques held 0.3-3 s
(:class:`controller.peers.explorer_peer.RandomHold`, the explorer peer's policy)
feed the bottom layer's SMDP transitions (:func:`bottom_transitions`); the bottom
layer is built by self-distribution; then each upper layer is learned from
exploration in which random settled lower modules run their greedy policies
(:class:`controller.learning.Explorer`), until a layer holds one module. The result
is saved with :func:`controller.learning.store.save`, the same kind of file
``strata demo`` writes.

Robot time is simulated time (the control period of ``[hal] period_s``). Seeded:
the same config and seed give the same file.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from controller.config import StrataConfig, learning_config
from controller.learning import (
    FeatureFrame,
    Hierarchy,
    LearningConfig,
    bottom_transitions,
)
from controller.learning.agents import BottomRefiner, RandomHold
from controller.learning.errors import LearningError
from controller.progress import Progress
from controller.sim import SimSession, run_episode
from controller.task import Features
from hal.errors import ConfigError

log = logging.getLogger(__name__)


@dataclass
class LayerTrainReport:
    """How one layer was learned: its exploration (robot s), data and modules."""

    level: int
    explore_s: float
    transitions: int
    modules: int
    settled: bool
    passes: int
    counts: list[int] = field(default_factory=list)
    outcomes: dict[str, int] = field(
        default_factory=dict
    )  # upper layers: how exploration steps ended
    build_wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class TrainReport:
    layers: list[LayerTrainReport] = field(default_factory=list)
    wall_s: float = 0.0

    def module_counts(self) -> list[int]:
        return [lr.modules for lr in self.layers]

    def to_dict(self) -> dict[str, Any]:
        return {
            "layers": [lr.to_dict() for lr in self.layers],
            "wall_s": self.wall_s,
            "module_counts": self.module_counts(),
        }


def random_frames(
    sim: SimSession, cfg: StrataConfig, seed: int, n: int, bar: Progress | None = None
) -> list[FeatureFrame]:
    """``n`` ticks of the explorer peer's random motion (``RandomHold``), in process:
    the bottom layer's per-frame stream, as the learner peer would collect it."""
    ex = cfg.explorer
    walk = RandomHold(seed, sim.period_s, ex.hold_min_s, ex.hold_max_s, ex.torques)
    frames: list[FeatureFrame] = []

    def policy(feats: Features, k: int) -> tuple[float, float]:
        left, right = walk.act(k)
        frames.append(FeatureFrame(feats.views(), (left, right), sim.period_s))
        return left, right

    run_episode(sim, policy, max_ticks=n, on_tick=_every(bar, n))
    return frames


def _torques(step: Any) -> tuple[float, float]:
    return float(step.left), float(step.right)


def _every(bar: Progress | None, n: int, ticks: int = 300) -> Callable[[int], None] | None:
    """A progress callback for ``run_episode``: the bar every ``ticks`` ticks and at the end."""
    if bar is None:
        return None

    def on_tick(k: int) -> None:
        if k % ticks == 0 or k == n - 1:
            bar.update(k + 1)

    return on_tick


def train_sim(
    cfg: StrataConfig,
    *,
    bottom_minutes: float,
    upper_minutes: float | Sequence[float],
    seed: int | None = None,
    lcfg: LearningConfig | None = None,
    max_layers: int | None = None,
    max_passes: int = 3,
    progress: bool = False,
    refine_minutes: Sequence[float] = (),
) -> tuple[Hierarchy, TrainReport]:
    """Explore and learn a whole hierarchy on the simulator.

    ``bottom_minutes``: robot minutes of random motion for the bottom layer;
    ``upper_minutes``: robot minutes of exploration for each upper layer (0: bottom
    layer only), or one value per layer 1, 2, ... (the last repeats upward, as a demo
    budget's ``explore_s``); ``max_layers``: stop after this many layers (default: the learner's
    ``upper.max_layers``); ``max_passes``: self-distribution passes over each layer's
    data (each added or moved module is refitted from all of it, so this bounds the
    cost; the report says whether the layer settled). Returns the hierarchy and what
    happened per layer. ``refine_minutes``: after the bottom layer is built, one directed
    pass per value (:class:`~controller.learning.agents.BottomRefiner`: its settled
    modules run at random for that many robot minutes) and layer 0 rebuilt from all
    its data, as ``strata demo`` does (docs/evaluation.md "Every seed").
    """
    if bottom_minutes <= 0:
        raise ConfigError(f"bottom exploration must be > 0 minutes, got {bottom_minutes!r}")
    uppers = (
        [float(upper_minutes)] if isinstance(upper_minutes, int | float) else list(upper_minutes)
    )
    if not uppers or min(uppers) < 0:
        raise ConfigError(f"upper exploration must be >= 0 minutes, got {upper_minutes!r}")
    seed = int(cfg.seed if seed is None else seed)
    lcfg = lcfg or learning_config(cfg, seed)
    h = Hierarchy(lcfg)
    rep = TrainReport()
    t0 = time.monotonic()
    bc = lcfg.bottom
    with SimSession(cfg, seed) as sim:
        dt = sim.period_s
        n = round(bottom_minutes * 60.0 / dt)
        bar = Progress(n, "ticks", label="bottom exploration ", enabled=progress)
        frames = random_frames(sim, cfg, seed, n, bar)
        bar.close()
        tr = bottom_transitions(frames, bc)
        tb = time.monotonic()
        br = _build(h, 0, tr, max_passes, seed, progress)
        rep.layers.append(_layer0_report(n * dt, len(tr), br, time.monotonic() - tb))
        for p, minutes in enumerate(refine_minutes):
            if minutes <= 0 or h.layers[0].n_modules < 2:
                break
            ex = cfg.explorer
            agent = BottomRefiner(
                h,
                bc,
                dt,
                seed * 100 + 50 + p,
                ex.refine_bonus,
                ex.refine_hold_max_s,
                ex.hold_min_s,
            )
            m = round(minutes * 60.0 / dt)
            bar = Progress(m, "ticks", label=f"layer 0 refinement {p + 1} ", enabled=progress)
            run_episode(
                sim,
                lambda feats, k, ag=agent: _torques(ag.act(k, feats.views())),
                max_ticks=m,
                on_tick=_every(bar, m),
            )
            bar.close()
            _, tr = agent.finish()
            assert tr is not None
            n += m
            tb = time.monotonic()
            br = _build(h, 0, tr, max_passes, seed, progress)
            rep.layers[0] = _layer0_report(n * dt, len(tr), br, time.monotonic() - tb)
        log.info(
            "layer 0: %d modules from %d transitions (%.0f s of motion)",
            br.n_modules,
            len(tr),
            n * dt,
        )
        limit = lcfg.upper.max_layers if max_layers is None else int(max_layers)
        k_all = n
        while h.needs_layer() and len(h.layers) < limit:
            level = len(h.layers)
            upper = uppers[min(level - 1, len(uppers) - 1)]
            if upper <= 0:
                break
            explorer = h.explorer(level, seed=seed + 1000 * level)
            m = round(upper * 60.0 / dt)
            bar = Progress(m, "ticks", label=f"layer {level} exploration ", enabled=progress)
            run_episode(
                sim,
                lambda feats, k, ex=explorer: ex.step(bc.state(feats.views()), dt).torques,
                max_ticks=m,
                on_tick=_every(bar, m),
            )
            bar.close()
            k_all += m
            utr = explorer.transitions()
            if len(utr) < 2:
                log.warning("layer %d: only %d exploration steps; stopping here", level, len(utr))
                break
            tb = time.monotonic()
            try:
                br = _build(h, level, utr, max_passes, seed, progress)
            except LearningError as exc:
                log.warning("layer %d not built: %s", level, exc)
                break
            rep.layers.append(
                LayerTrainReport(
                    level,
                    m * dt,
                    len(utr),
                    br.n_modules,
                    br.settled,
                    br.passes,
                    list(br.counts),
                    dict(explorer.outcomes),
                    time.monotonic() - tb,
                )
            )
            log.info(
                "layer %d: %d modules from %d steps (%s)",
                level,
                br.n_modules,
                len(utr),
                dict(explorer.outcomes),
            )
    rep.wall_s = time.monotonic() - t0
    return h, rep


def _layer0_report(motion_s: float, n_tr: int, br: Any, build_s: float) -> LayerTrainReport:
    """The bottom layer's line of the report, from its build's result."""
    return LayerTrainReport(
        0, motion_s, n_tr, br.n_modules, br.settled, br.passes, list(br.counts), {}, build_s
    )


def _build(h: Hierarchy, level: int, tr: Any, max_passes: int, seed: int, progress: bool) -> Any:
    """``h.build_layer`` with a progress bar over its passes (a layer can take minutes)."""
    bar = Progress(
        max_passes * len(tr), "states", label=f"layer {level} self-distribution ", enabled=progress
    )

    def step(p: int, n: int, total: int, modules: int) -> None:
        bar.label = f"layer {level} self-distribution (pass {p + 1}, {modules} modules) "
        bar.update(p * total + n)

    try:
        rep = h.build_layer(level, tr, max_passes=max_passes, seed=seed, on_step=step)
        bar.total = max(1, bar.done)  # settled before max_passes: that was all the work
        bar.update(bar.done)
        return rep
    finally:
        bar.close()
