"""The bottom layer, learned offline from a recorded exploration (``strata train --log
FILE -o HIERARCHY``).

The log holds, for every tick, what the vision saw (``vision/goal``) and the torques
the explorer sent for that tick (``wheels/command``). Paired by tick they are exactly
the per-frame stream the learner peer collects online, and they go through the same
:func:`~controller.learning.transitions.bottom_transitions` cut and the same
:meth:`~controller.learning.hierarchy.Hierarchy.build_layer`, with the run's own
``[learning]`` settings and seed from the log's metadata: the same data and seed
give the same hierarchy as learning online.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller import messages
from controller.config import StrataConfig, learning_config
from controller.learning.config import LearningConfig
from controller.learning.hierarchy import BuildReport, Hierarchy
from controller.learning.store import save
from controller.learning.transitions import FeatureFrame, Transitions, bottom_transitions
from controller.mcaplog.reader import iter_decoded, run_metadata
from controller.task import Features
from hal.errors import ConfigError

log = logging.getLogger(__name__)

#: command sources that are random exploration of the bottom layer
EXPLORATION_SOURCES = ("explorer", "explore0")


@dataclass
class LogFrames:
    frames: list[FeatureFrame]
    ticks: int  # vision ticks in the log
    paired: int  # of them with an exploration command
    period_s: float
    config: StrataConfig  # the run's, as the log recorded it
    seed: int | None


def frames_from_log(path: str | Path) -> LogFrames:
    """The per-frame stream of an exploration log: one frame per tick that has both a
    vision message and an exploration command, in tick order."""
    meta = run_metadata(path)
    cfg = recorded_config(path, meta.get("config"))
    period, robot = cfg.hal.period_s, cfg.robot.id
    vision: dict[int, Any] = {}
    commands: dict[int, Any] = {}
    topics = [messages.key(robot, "vision/goal"), messages.key(robot, "wheels/command")]
    for m in iter_decoded(path, topics=topics):
        if m.topic.endswith("/vision/goal"):
            vision.setdefault(int(m.message.tick), m.message)
        elif m.message.source in EXPLORATION_SOURCES:
            commands.setdefault(int(m.message.tick), m.message)
    frames = []
    for tick in sorted(vision):
        cmd = commands.get(tick)
        if cmd is None:
            continue
        frames.append(
            FeatureFrame(
                Features.from_message(vision[tick]).views(),
                (float(cmd.left), float(cmd.right)),
                period,
            )
        )
    return LogFrames(frames, len(vision), len(frames), period, cfg, meta.get("seed"))


def recorded_config(path: str | Path, recorded: Any) -> StrataConfig:
    """The run config a log recorded (its ``strata.run`` metadata), checked: a
    :class:`ConfigError` of one line if it is missing, lacks the ``[hal]`` or
    ``[robot]`` table this reads, or holds a value this version does not take."""
    if not recorded:
        raise ConfigError(f"{path}: no strata.run metadata (config): is it a Strata log?")
    if not isinstance(recorded, dict):
        raise ConfigError(f"{path}: the recorded run config is not a table: {recorded!r}")
    missing = [t for t in ("hal", "robot") if not isinstance(recorded.get(t), dict)]
    if missing:
        raise ConfigError(
            f"{path}: the recorded run config has no [{'] or ['.join(missing)}] table "
            "(a log of another program, or a damaged metadata record)"
        )
    try:
        return StrataConfig.from_dict(recorded)
    except ConfigError as exc:
        raise ConfigError(f"{path}: the recorded run config: {exc}") from None


def transitions_from_frames(frames: list[FeatureFrame], lcfg: LearningConfig) -> Transitions:
    return bottom_transitions(frames, lcfg.bottom)


def train_bottom(
    tr: Transitions, lcfg: LearningConfig, *, max_passes: int = 5
) -> tuple[Hierarchy, BuildReport]:
    h = Hierarchy(lcfg)
    rep = h.build_layer(0, tr, max_passes=max_passes)
    return h, rep


def train_from_log(
    path: str | Path, out: str | Path, *, seed: int | None = None, max_passes: int = 5
) -> dict[str, Any]:
    lf = frames_from_log(path)
    if not lf.frames:
        raise ConfigError(
            f"{path}: no tick has both vision/goal and an exploration command "
            f"(sources {', '.join(EXPLORATION_SOURCES)}): not an exploration log"
        )
    lcfg = learning_config(lf.config, seed)
    tr = transitions_from_frames(lf.frames, lcfg)
    h, rep = train_bottom(tr, lcfg, max_passes=max_passes)
    save(h, out)
    return {
        "log": str(path),
        "out": str(out),
        "ticks": lf.ticks,
        "frames": lf.paired,
        "transitions": len(tr),
        "seed": lcfg.seed,
        "modules": rep.n_modules,
        "settled": rep.settled,
        "passes": rep.passes,
        "events": rep.kinds(),
    }
