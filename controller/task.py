"""The navigation task of the paper's section 3: targets given as sensor readings,
when a target counts as reached, and where episodes start.

A *target* is what the vision reads with the robot at the target pose (the paper's
"reading the sensor information when the robot is at the target position"): per
camera, whether the goal is visible and its centroid (u, v) in [0, 1].

The robot has reached a target when every camera agrees with it: the goal is seen
by the same cameras, and each such camera's centroid lies within ``tol`` of the
target's (default: half a grid cell of the 9 x 9 bottom-layer grid, 1/16), judged on
the target state itself, not on the goal of the module nearest to it
(ALGORITHM.md 8, last point).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controller.learning.contrib import AREA_KEY
from controller.messages import CAMERAS
from hal.coerce import Section, setting
from hal.errors import ConfigError

if TYPE_CHECKING:  # the config (TaskConfig) loads without OpenCV
    from controller.vision.segment import BlobResult

#: half a cell of the 9 x 9 grid over [0, 1]
DEFAULT_TOL = 1.0 / 16


@dataclass
class TaskConfig(Section):
    """The task's success (the ``[task]`` table; :mod:`controller.hold`).

    hold_s: a target counts as reached when the robot has stayed within its tolerance
        this long, s of robot time, without a break (0: one observation, the old test).
    hold: what drives after the first reach: "servo" (a visual servo on the target's
        features), "coast" (zero torque) or "strategy" (the strategy goes on).
    commit_s: an upper layer's choice keeps control until the lower module it
        activated is at its goal, at most this long, s (0: every step decides afresh;
        :class:`controller.learning.TaskStrategy`'s ``commit_steps``).
    """

    WHERE = "task"

    hold_s: float = setting(2.0, ge=0.0, le=600.0)
    hold: str = setting("servo", choices=("servo", "coast", "strategy"))
    commit_s: float = setting(1.0, ge=0.0, le=600.0)

    def commit_steps(self, period_s: float) -> int:
        return round(self.commit_s / period_s)


@dataclass(frozen=True)
class Features:
    """The goal as the cameras see it: camera -> (u, v), or None where not visible;
    ``omni_area``: the goal's area in the omni image, px, where the omni camera sees it
    (None in records made before it was kept)."""

    wide: tuple[float, float] | None
    omni: tuple[float, float] | None
    omni_area: float | None = None

    def views(self) -> dict[str, tuple[float, float] | None]:
        """camera -> (u, v) or None; with the omni area, also ``contrib.AREA_KEY`` ->
        (area px, 0) (what the bottom layer's range block reads, if it has one)."""
        out = {"wide": self.wide, "omni": self.omni}
        if self.omni is not None and self.omni_area is not None:
            out[AREA_KEY] = (float(self.omni_area), 0.0)
        return out

    @property
    def visible(self) -> bool:
        return self.wide is not None or self.omni is not None

    @classmethod
    def from_blobs(cls, wide: BlobResult, omni: BlobResult) -> Features:
        return cls(
            (wide.u, wide.v) if wide.visible else None,
            (omni.u, omni.v) if omni.visible else None,
            float(omni.area_px) if omni.visible else None,
        )

    @classmethod
    def from_message(cls, msg: Any) -> Features:
        """From a ``strata.VisionGoal`` message."""
        w, o = msg.goal_wide, msg.goal_omni
        return cls(
            (w.u, w.v) if w.visible else None,
            (o.u, o.v) if o.visible else None,
            float(o.area_px) if o.visible else None,
        )

    def as_vector(self) -> np.ndarray:
        """[visible_w, u_w, v_w, visible_o, u_o, v_o] (u, v = 0 where not visible)."""
        out = []
        for view in (self.wide, self.omni):
            out += [1.0, *view] if view is not None else [0.0, 0.0, 0.0]
        return np.asarray(out, dtype=np.float32)


@dataclass(frozen=True)
class Target:
    """A named target state, with the pose it was recorded at (for reports only)."""

    name: str
    features: Features
    pose: tuple[float, float, float] | None = None  # x, y (m), yaw (rad) in the field frame

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "features": asdict(self.features), "pose": self.pose}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Target:
        try:
            f = d["features"]
            area = f.get("omni_area")
            feats = Features(
                *(tuple(f[c]) if f.get(c) is not None else None for c in CAMERAS),  # type: ignore[arg-type]
                omni_area=float(area) if area is not None else None,
            )
            pose = tuple(d["pose"]) if d.get("pose") is not None else None
            return cls(str(d["name"]), feats, pose)  # type: ignore[arg-type]
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"bad target record {d!r}: {exc}") from None


def reached(now: Features, target: Features, tol: float = DEFAULT_TOL) -> bool:
    """True when ``now`` is at ``target`` (same cameras see the goal, each within tol)."""
    if not target.visible:
        return False
    for a, b in ((now.wide, target.wide), (now.omni, target.omni)):
        if (a is None) != (b is None):
            return False
        if a is not None and b is not None and max(abs(a[0] - b[0]), abs(a[1] - b[1])) > tol:
            return False
    return True


# -- poses --------------------------------------------------------------------------------
#: named target poses, relative to the goal: (distance in front of the goal's face,
#: lateral offset (+ left seen from the field), heading offset from facing the goal)
TARGET_POSES: dict[str, tuple[float, float, float]] = {
    "front": (1.0, 0.0, 0.0),  # the paper's: in front of the goal, watching it
    "near": (0.7, 0.0, 0.0),  # closer in front: the goal fills the wide image
    # the goal seen from the left / right (the distance: docs/evaluation.md, pose sweep)
    "left": (2.0, 1.2, 0.0),
    "right": (2.0, -1.2, 0.0),
    # The goal seen from far, both cameras seeing it: beyond ~3 m the wide camera loses
    # the goal and the omni features no longer resolve distance (docs/evaluation.md,
    # "The far target"), so a farther target would be reached by turning on the spot.
    "far": (2.5, 0.0, 0.0),
}


def target_offsets(name: str) -> tuple[float, float, float]:
    """(distance, lateral, heading offset) of a target: a named one (:data:`TARGET_POSES`)
    or a spec ``NAME=D:LAT[:DYAW_DEG]``: D m in front of the goal's face, LAT m to its
    left seen from the field (negative: right), facing the goal's centre turned by DYAW
    degrees (counter-clockwise). ``side=1.5:0.6`` is 1.5 m in front, 0.6 m to the left."""
    if name in TARGET_POSES:
        return TARGET_POSES[name]
    label, sep, spec = name.partition("=")
    if not sep:
        raise ConfigError(
            f"unknown target {name!r}; known: {', '.join(TARGET_POSES)}, "
            "or NAME=D:LAT[:DYAW_DEG] (metres in front of / left of the goal)"
        )
    try:
        parts = [float(v) for v in spec.split(":")]
    except ValueError:
        parts = []
    if label in TARGET_POSES:
        raise ConfigError(
            f"bad target spec {name!r}: {label!r} is a named target; give the spec another name"
        )
    if not label or len(parts) not in (2, 3) or not all(math.isfinite(v) for v in parts):
        raise ConfigError(
            f"bad target spec {name!r}: want NAME=D:LAT[:DYAW_DEG], e.g. side=1.5:0.6"
        )
    if parts[0] <= 0:
        raise ConfigError(
            f"bad target spec {name!r}: the distance in front of the goal must be > 0 m"
        )
    d, lat = parts[0], parts[1]
    dyaw = math.radians(parts[2]) if len(parts) == 3 else 0.0
    return d, lat, dyaw


def target_label(name: str) -> str:
    """The name part of a target (``side`` of ``side=1.5:0.6``)."""
    return name.partition("=")[0]


def target_pose(name: str, goal_xy: tuple[float, float]) -> tuple[float, float, float]:
    """Field pose (x, y, yaw) of a target (:func:`target_offsets`), the robot facing the
    goal's centre (turned by the spec's heading offset)."""
    d, lat, dyaw = target_offsets(name)
    x, y = goal_xy[0] - d, goal_xy[1] + lat
    yaw = math.atan2(goal_xy[1] - y, goal_xy[0] - x) + dyaw
    return x, y, yaw


def far_start(
    rng: np.random.Generator,
    field_length_m: float,
    field_width_m: float,
    margin_m: float = 0.6,
    min_distance_m: float = 5.0,
    goal_xy: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, float, float]:
    """A random start "far from the goal, facing away from it" (paper 3.2): at least
    ``min_distance_m`` from the goal, heading within 45 degrees of straight away."""
    hl, hw = field_length_m / 2 - margin_m, field_width_m / 2 - margin_m
    for _ in range(1000):
        x, y = float(rng.uniform(-hl, hl)), float(rng.uniform(-hw, hw))
        if math.hypot(x - goal_xy[0], y - goal_xy[1]) >= min_distance_m:
            away = math.atan2(y - goal_xy[1], x - goal_xy[0])
            return x, y, away + float(rng.uniform(-math.pi / 4, math.pi / 4))
    raise ConfigError(f"no start {min_distance_m} m from the goal fits in the field")


def save_targets(path: str | Path, targets: list[Target]) -> None:
    Path(path).write_text(json.dumps([t.to_dict() for t in targets], indent=2))


def load_targets(path: str | Path) -> list[Target]:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read targets from {path}: {exc}") from None
    if not isinstance(data, list):
        raise ConfigError(f"{path}: expected a list of targets")
    return [Target.from_dict(d) for d in data]
