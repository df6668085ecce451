"""A hierarchy learned offline from recorded explorations (``strata train --log A.mcap
[B.mcap ...] -o HIERARCHY``): layer 0 from random exploration, pooled over the logs,
each upper layer from the logs that explored it (:func:`train_from_logs`).

The log holds, for every tick, what the vision saw (``vision/goal``) and the torques
the explorer sent for that tick (``wheels/command``). Paired by tick they are exactly
the per-frame stream the learner peer collects online, and they go through the same
:func:`~controller.learning.transitions.bottom_transitions` cut and the same
:meth:`~controller.learning.hierarchy.Hierarchy.build_layer`, with the run's own
``[learning]`` settings and seed from the log's metadata: the same data and seed
give the same hierarchy as learning online.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller import messages
from controller.config import StrataConfig, learning_config
from controller.learning.agents.explore import lower_layers, step_from_detail
from controller.learning.config import LearningConfig
from controller.learning.hierarchy import BuildReport, Hierarchy
from controller.learning.store import save
from controller.learning.transitions import FeatureFrame, Transitions, bottom_transitions
from controller.mcaplog.reader import iter_decoded, run_metadata
from controller.task import Features
from hal.errors import ConfigError

log = logging.getLogger(__name__)

#: command sources that are random exploration of the bottom layer
EXPLORATION_SOURCES = ("explorer", "explore0", "refine0")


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


@dataclass
class UpperLog:
    """An upper-layer exploration log: the layer it explored, the lower layers it ran
    over (module ids and goals, from its ``explore_start`` event) and its transitions
    (one per ``explore_step`` event); ``bad``: events whose detail did not decode."""

    path: str
    level: int
    lower: list[dict[str, list[int]]]
    items: list[tuple[Any, Any, Any, float]]
    config: dict[str, Any]
    seed: int | None
    bad: int = 0


def upper_from_log(path: str | Path) -> UpperLog | None:
    """The upper-layer experience of ``path``, or None if it is no upper exploration."""
    meta = run_metadata(path)
    cfg = meta.get("config") or {}
    robot = recorded_config(path, cfg).robot.id  # checked: one line if unusable
    start: dict[str, Any] | None = None
    items, bad = [], 0
    topic = messages.key(robot, "learner/events")
    for m in iter_decoded(path, topics=[topic]):
        kind = m.message.kind
        if kind not in ("explore_start", "explore_step"):
            continue
        try:
            detail = json.loads(m.message.detail_json)
            if kind == "explore_start":
                if start is None:
                    start = {"level": int(detail["level"]), "lower": list(detail["lower"])}
            else:
                items.append(step_from_detail(detail))
        except (KeyError, TypeError, ValueError):
            bad += 1  # a malformed event is counted and left out, never a crash
    if start is None:
        return None
    return UpperLog(str(path), start["level"], start["lower"], items, cfg, meta.get("seed"), bad)


def _learning_key(cfg: dict[str, Any]) -> dict[str, Any]:
    d = learning_config(cfg).to_dict()
    d.pop("seed", None)
    return d


def train_from_logs(
    paths: list[str | Path],
    out: str | Path,
    *,
    seed: int | None = None,
    max_passes: int = 5,
    say: Any = None,
) -> dict[str, Any]:
    """A hierarchy from several exploration logs, e.g. one per battery: layer 0 from
    every random-exploration log's transitions pooled, each layer L >= 1 from the
    ``explore_step`` events of the logs that explored layer L. Each log is cut into
    transitions alone, so no transition spans two logs. An upper log counts only if it
    ran over the same lower layers as the ones rebuilt here (the same bottom logs and
    seed), else a one-line error says which log and why. The learning settings are
    the first log's and every log must have the same; the seed is the first
    random-exploration log's (``seed`` overrides). ``say(str)`` is told the progress."""
    say = say or (lambda _msg: None)
    if not paths:
        raise ConfigError("strata train: give at least one --log FILE")
    bottom: list[tuple[str, LogFrames]] = []
    upper: dict[int, list[UpperLog]] = {}
    first_cfg: dict[str, Any] | None = None
    for p in paths:
        up = upper_from_log(p)
        cfg = up.config if up is not None else None
        if up is None:
            lf = frames_from_log(p)
            if not lf.frames:
                raise ConfigError(
                    f"{p}: no tick has both vision/goal and an exploration command "
                    f"(sources {', '.join(EXPLORATION_SOURCES)}) and no explore_start "
                    "event: not an exploration log"
                )
            bottom.append((str(p), lf))
            cfg = lf.config
            say(f"{p}: random exploration, {lf.paired} frames of {lf.ticks} ticks")
        else:
            upper.setdefault(up.level, []).append(up)
            say(
                f"{p}: exploration of layer {up.level}, {len(up.items)} transitions"
                + (f" ({up.bad} malformed events left out)" if up.bad else "")
            )
        assert cfg is not None
        if first_cfg is None:
            first_cfg = cfg
        elif _learning_key(cfg) != _learning_key(first_cfg):
            raise ConfigError(
                f"{p}: its [learning] settings differ from {paths[0]}'s: experience "
                "learned under other settings cannot be pooled"
            )
    if not bottom:
        raise ConfigError(
            "strata train: no random-exploration log among the logs: layer 0 needs one"
        )
    assert first_cfg is not None
    lcfg = learning_config(first_cfg, seed if seed is not None else bottom[0][1].seed)
    tr = Transitions.empty()
    for _p, lf in bottom:  # cut per log: no transition spans two logs
        tr = tr.concat(transitions_from_frames(lf.frames, lcfg))
    say(f"building layer 0 from {len(tr)} transitions of {len(bottom)} logs")
    h = Hierarchy(lcfg)
    reports = [h.build_layer(0, tr, max_passes=max_passes)]
    layers = [{"level": 0, "logs": len(bottom), "transitions": len(tr)}]
    for level in sorted(upper):
        if level != len(h.layers):
            raise ConfigError(
                f"{upper[level][0].path} explored layer {level}, but the logs give layers "
                f"0..{len(h.layers) - 1} only (give the logs of layer {len(h.layers)} too)"
            )
        mine = lower_layers(h, level)
        for up in upper[level]:
            if up.lower != mine:
                sizes = [len(x["ids"]) for x in up.lower]
                raise ConfigError(
                    f"{up.path} explored layer {level} over lower layers of {sizes} modules "
                    f"that the logs given do not rebuild (here: {[len(x['ids']) for x in mine]}): "
                    "give the same lower-layer logs and seed it was explored with"
                )
        tr_up = Transitions.from_list([it for up in upper[level] for it in up.items])
        if len(tr_up) == 0:
            raise ConfigError(f"no transitions for layer {level} in its logs")
        say(f"building layer {level} from {len(tr_up)} transitions of {len(upper[level])} logs")
        reports.append(h.build_layer(level, tr_up, max_passes=max_passes))
        layers.append({"level": level, "logs": len(upper[level]), "transitions": len(tr_up)})
    save(h, out)
    for row, rep in zip(layers, reports, strict=True):
        row.update(
            modules=rep.n_modules, settled=rep.settled, passes=rep.passes, events=rep.kinds()
        )
    lf0 = bottom[0][1]
    return {
        "logs": [str(p) for p in paths],
        "out": str(out),
        "ticks": sum(lf.ticks for _p, lf in bottom),
        "frames": sum(lf.paired for _p, lf in bottom),
        "transitions": layers[0]["transitions"],
        "seed": lcfg.seed,
        "modules": reports[0].n_modules,
        "settled": reports[0].settled,
        "passes": reports[0].passes,
        "events": reports[0].kinds(),
        "layers": layers,
        "period_s": lf0.period_s,
    }


def train_from_log(
    path: str | Path, out: str | Path, *, seed: int | None = None, max_passes: int = 5
) -> dict[str, Any]:
    """:func:`train_from_logs` of one log."""
    res = train_from_logs([path], out, seed=seed, max_passes=max_passes)
    res["log"] = str(path)
    return res
