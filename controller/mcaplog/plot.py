"""``strata log plot``: pictures of what a run did, from its MCAP log alone.

:func:`plot_log` reads a finished Strata log and writes PNGs (matplotlib, Agg backend):

- ``log_path.png``: the robot's and the ball's paths on the field (``sim/pose``), with
  the field's walls and the goal taken from the run's config in the log's ``strata.run``
  metadata (``sim.world`` merged over ``sim_backend/world.toml``,
  :func:`controller.field.field_geometry`); without a usable world config, the paths'
  own extent.
- ``log_wheels.png``: wheel torques over time, measured (``wheels/state`` torque_nm) and
  commanded (``wheels/command`` left/right, scaled by the drive's torque limit to N m).
- ``log_drive.png`` (a CAN run's log): the drives' bus voltage and current and their
  motor and FET temperatures per wheel (``wheels/state``, at ``can.telemetry_period_s``).
- ``log_vision_time.png``: goal and ball centroids (u, v) per camera over time
  (``vision/goal``), gaps where the blob is not seen.
- ``log_vision_image.png``: the same centroids as a scatter over each image plane.
- ``log_activations.png`` (if the log holds ``learner/activations``): per layer, each
  module's goal-state activation over time, the active module as bar segments on top
  (the paper's figs. 9-11).
- ``log_goals.png`` (if the log holds ``learner/events``): the bottom modules' goal
  states over each camera's image plane (the paper's figs. 7, 8), from the add / move /
  delete events replayed in order, or from the ``hierarchy_loaded`` events of a run that
  loaded its hierarchy (the demo's task), on the bottom layer's grid as the run
  configured it (``[learning.bottom]`` in the log's config; the learner's default
  otherwise), over a frame of each camera from the log (the last that saw the goal).

Time on every time axis is robot time: ``tick * hal.period_s`` (s), the same clock for
every topic, whatever the wall-clock speed of the run (lockstep runs faster than real
time). Image coordinates are normalised: u right, v down, both in [0, 1].

This module reads the log; the figures are drawn by :mod:`controller.mcaplog.plot_figures`.
"""

from __future__ import annotations

import json
import logging
import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller import messages
from controller.field import FieldGeometry, field_geometry
from controller.learning.config import BottomConfig
from controller.learning.contrib import node_positions
from controller.mcaplog.errors import LogFileError, LogFormatError
from controller.mcaplog.reader import iter_raw, read_metadata, run_metadata
from controller.mcaplog.writer import TIME_METADATA_NAME

log = logging.getLogger(__name__)

_PLOT_TOPICS = (
    "sim/pose",
    "wheels/state",
    "wheels/command",
    "vision/goal",
    "learner/activations",
    "learner/events",
)
_DPI = 110


@dataclass
class LogData:
    """The decoded messages :func:`plot_log` needs, per topic in log order."""

    path: Path
    robot: str
    seed: int | None
    config: dict[str, Any]
    period_s: float
    log_span_s: float
    msgs: dict[str, list[Any]] = field(default_factory=lambda: defaultdict(list))
    #: the bottom layer's state layout (ALGORITHM.md 1): grid_n x grid_n nodes per camera
    grid_n: int = BottomConfig.grid_n
    cameras: tuple[str, ...] = messages.CAMERAS
    #: each bottom state's (camera, u, v) by index (``BottomConfig.positions``): square,
    #: polar and range-product grids alike; None entries (a range block) have no place
    positions: list[tuple[str, float, float] | None] = field(
        default_factory=lambda: BottomConfig().positions()
    )
    #: camera -> (tick, RGB image) of a frame to draw behind the goals (make_figures reads it)
    frames: dict[str, tuple[int, np.ndarray]] = field(default_factory=dict)

    def times(self, topic: str) -> np.ndarray:
        """Robot time (s) of each message of ``topic``: its ``tick`` times the period."""
        return np.array([m.tick for m in self.msgs[topic]], dtype=float) * self.period_s

    @property
    def ticks(self) -> int:
        ts = [
            m.tick for t in ("sim/pose", "wheels/state", "vision/goal") for m in self.msgs[t][-1:]
        ]
        return int(max(ts)) + 1 if ts else 0

    def title(self, what: str) -> str:
        seed = "?" if self.seed is None else str(self.seed)
        return (
            f"{what}\n{self.path.name}: seed {seed}, {self.ticks * self.period_s:.1f} s robot "
            f"time ({self.ticks} ticks), "
            + (
                f"{self.log_span_s:.1f} s wall"
                if self.log_span_s == self.log_span_s
                else "wall time unknown"
            )
        )


def load_log(path: str | os.PathLike[str]) -> LogData:
    """Read the plot topics of a finished Strata log (images are not read).

    Raises:
        LogFileError: missing or unreadable file.
        LogTruncatedError: an unfinished log (run ``strata log recover`` first).
        LogFormatError: not an MCAP file, or not a Strata log (no ``strata.run``
            metadata), or a message that does not decode.
    """
    p = Path(path)
    run = run_metadata(p)
    cfg = run["config"]
    try:
        robot = str(cfg["robot"]["id"])
        period_s = float(cfg["hal"]["period_s"])
    except (KeyError, TypeError, ValueError):
        raise LogFormatError(
            f"{p}: the run config in the log lacks robot.id or hal.period_s"
        ) from None
    data = LogData(p, robot, run["seed"], cfg, period_s, 0.0)
    b = bottom_config(cfg)  # once: a config that does not parse warns once
    data.grid_n, data.cameras, data.positions = int(b.grid_n), tuple(b.cameras), b.positions()
    keys = [messages.key(robot, t) for t in _PLOT_TOPICS]
    first = last = None
    for m in iter_raw(p, keys):
        topic = m.topic.split("/", 2)[2]
        try:
            data.msgs[topic].append(messages.decode(topic, m.data))
        except messages.MessageError as e:
            raise LogFormatError(
                f"{p}: a {topic} message at log time {m.log_time_ns} ns does not decode: {e}"
            ) from None
        first = m.log_time_ns if first is None else first
        last = m.log_time_ns
    if first is not None and last is not None:
        data.log_span_s = (last - first) / 1e9
    if run.get("time_base") == "robot":  # log times are robot time: the wall span is beside
        wall = read_metadata(p).get(TIME_METADATA_NAME, {}).get("wall_duration_s", "")
        data.log_span_s = float(wall) if wall else float("nan")
    return data


def bottom_config(cfg: dict[str, Any]) -> BottomConfig:
    """The run's bottom-layer settings: the ``[learning]`` table in the log's config,
    else (not readable) the learner's defaults."""
    from controller.learning.config import LearningConfig

    try:
        return LearningConfig.from_dict(dict(cfg.get("learning") or {})).bottom
    except Exception as e:  # a log from another version must still plot
        log.warning("the log's [learning] settings are not usable (%s); the default grid", e)
        return LearningConfig().bottom


def bottom_grid(cfg: dict[str, Any]) -> tuple[int, tuple[str, ...]]:
    """(nodes per image axis, cameras) of the run's bottom layer (:func:`bottom_config`)."""
    b = bottom_config(cfg)
    return int(b.grid_n), tuple(b.cameras)


def bottom_goals(events: list[Any]) -> dict[int, int]:
    """The bottom layer's final goal set, module id -> state index, from its events in
    order: ``hierarchy_loaded`` (a run that loads its hierarchy, as the task does) sets
    the loaded layer's goals, ``add`` and ``move`` set a module's goal state, ``delete``
    removes the module; other kinds (a layer built, ...) do not change goals. Module
    numbers are stable ids (a delete does not renumber the others)."""
    goals: dict[int, int] = {}
    for e in events:
        if e.layer != 0:
            continue
        if e.kind == "hierarchy_loaded":
            d = json.loads(e.detail_json or "{}")
            goals = {int(i): int(g) for i, g in zip(d["ids"], d["goals"], strict=True)}
        elif e.kind in ("add", "move"):
            goals[int(e.module)] = int(e.state)
        elif e.kind == "delete":
            goals.pop(int(e.module), None)
    return goals


def loaded_from(events: list[Any]) -> str | None:
    """The file the run's hierarchy was loaded from (its ``hierarchy_loaded`` events),
    or None if the run built its own or loaded none."""
    for e in events:
        if e.kind == "hierarchy_loaded":
            return str(json.loads(e.detail_json or "{}").get("path"))
    return None


def camera_frames(
    path: str | os.PathLike[str],
    robot: str,
    cameras: tuple[str, ...] = messages.CAMERAS,
    ticks: dict[str, int] | None = None,
) -> dict[str, tuple[int, np.ndarray]]:
    """One recorded frame per camera, camera -> (tick, H x W x 3 uint8 RGB): the frame
    of ``ticks[camera]`` if given and logged, else the camera's last frame; cameras
    the log has no images of are left out (a log recorded without them)."""
    keys = {messages.key(robot, f"camera/{c}/image"): c for c in cameras}
    found: dict[str, tuple[int, bytes]] = {}
    want = ticks or {}
    for m in iter_raw(path, list(keys)):
        cam = keys[m.topic]
        if cam in want and found.get(cam, (None,))[0] == want[cam]:
            continue  # the asked-for frame is had
        found[cam] = (int(m.sequence), m.data)
    out: dict[str, tuple[int, np.ndarray]] = {}
    for cam, (tick, raw) in found.items():
        try:
            out[cam] = (tick, messages.image_array(messages.decode(f"camera/{cam}/image", raw)))
        except (messages.MessageError, ValueError) as e:
            log.warning(
                "the %s frame at tick %d does not decode (%s): no image behind", cam, tick, e
            )
    return out


def goal_ticks(data: LogData) -> dict[str, int]:
    """Per camera, the first tick its vision saw the goal nearest the image's centre
    (a frame that shows the goal, as the paper's figs. 7-8 do)."""
    best: dict[str, tuple[float, int]] = {}
    for m in data.msgs["vision/goal"]:
        for cam in data.cameras:
            b = getattr(m, f"goal_{cam}")
            off = abs(b.u - 0.5) + abs(b.v - 0.5)
            if b.visible and (cam not in best or off < best[cam][0]):
                best[cam] = (off, int(m.tick))
    return {cam: tick for cam, (_off, tick) in best.items()}


def state_to_image(
    i: int,
    grid_n: int = BottomConfig.grid_n,
    cameras: tuple[str, ...] = messages.CAMERAS,
    positions: list[tuple[str, float, float] | None] | None = None,
) -> tuple[str, float, float]:
    """(camera, u, v) of bottom-layer representative state ``i`` (ALGORITHM.md 1), with
    ``n = grid_n``: camera ``cameras[i // n**2]``, node (k, l) = (i % n, (i // n) % n)
    at (k / (n - 1), l / (n - 1)); the default is the learner's 9 x 9 grid. With
    ``positions`` (``BottomConfig.positions``: a polar or range-product omni grid too)
    the place is looked up there."""
    places = node_positions(cameras, grid_n) if positions is None else positions
    found = places[i] if 0 <= i < len(places) else None
    if found is None:
        raise LogFormatError(
            f"bottom-layer state {i} has no place on an image plane (states 0..{len(places) - 1})"
        )
    return found


def make_figures(data: LogData) -> dict[str, Any]:
    """name -> matplotlib Figure of every plot the log's data allows, in a fixed order:
    path, wheels, drive, vision_time, vision_image, activations, goals; a plot whose topics
    the log lacks is left out. ``plot_log`` writes each as ``log_<name>.png``."""
    from controller.mcaplog.plot_figures import (
        fig_activations,
        fig_drive,
        fig_goals,
        fig_path,
        fig_vision_image,
        fig_vision_time,
        fig_wheels,
        has_telemetry,
    )

    makers = [
        ("path", ("sim/pose",), fig_path),
        ("wheels", ("wheels/state", "wheels/command"), fig_wheels),
        ("drive", ("wheels/state",), fig_drive),
        ("vision_time", ("vision/goal",), fig_vision_time),
        ("vision_image", ("vision/goal",), fig_vision_image),
        ("activations", ("learner/activations",), fig_activations),
        ("goals", ("learner/events",), fig_goals),
    ]
    figs: dict[str, Any] = {}
    for name, topics, make in makers:
        if name == "goals" and data.msgs["learner/events"] and not data.frames:
            data.frames = camera_frames(data.path, data.robot, data.cameras, goal_ticks(data))
        if name == "drive" and not has_telemetry(data.msgs["wheels/state"]):
            continue  # the simulator measures no bus voltage or temperatures
        if any(data.msgs[t] for t in topics):
            figs[name] = make(data)
        else:
            log.info("no %s in %s: no %s plot", " / ".join(topics), data.path.name, name)
    return figs


def plot_log(path: str | os.PathLike[str], out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write the PNGs of a finished Strata log into ``out_dir`` (created if needed).

    Returns the files written, in a fixed order. A plot is made only if the log holds
    its topics (the learner's only with ``learner/activations`` / ``learner/events``).

    Raises:
        LogFileError: the log is missing or ``out_dir`` cannot be made.
        LogTruncatedError: unfinished log: run ``strata log recover`` first.
        LogFormatError: not an MCAP file, or not a Strata log.
    """
    import matplotlib

    matplotlib.use("Agg")  # no display needed; Figure() below never touches pyplot
    data = load_log(path)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise LogFileError(f"cannot create the output directory {out}: {e}") from None
    if not any(data.msgs[t] for t in _PLOT_TOPICS):
        raise LogFormatError(
            f"{path}: a Strata log, but it holds none of the plotted topics "
            f"({', '.join(_PLOT_TOPICS)}) for robot {data.robot!r}"
        )
    written: list[Path] = []
    for name, fig in make_figures(data).items():
        f = out / f"log_{name}.png"
        fig.savefig(f, dpi=_DPI)
        written.append(f)
        log.info("wrote %s", f)
    return written


__all__ = [
    "FieldGeometry",
    "LogData",
    "bottom_goals",
    "bottom_config",
    "bottom_grid",
    "camera_frames",
    "field_geometry",
    "goal_ticks",
    "load_log",
    "loaded_from",
    "make_figures",
    "plot_log",
    "state_to_image",
]
