"""The simulator and the vision in one process, no bus: for what needs many
episodes fast (``strata evaluate``, the Gymnasium environment) and for recording
target states. The same hardware backend, the same segmentation and the same
command scaling as the peers, so what is measured here is what the stack does.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controller.task import Features, Target, reached, target_pose
from controller.vision.segment import Segmenter
from hal.errors import ConfigError
from hal.hardware import SimControls
from hal.registry import open_hardware

#: a policy maps the current features (and the tick) to normalised torques
Policy = Callable[[Features, int], tuple[float, float]]


@dataclass
class Observation:
    features: Features
    images: dict[str, np.ndarray]
    blobs: dict[str, Any]


@dataclass
class EpisodeResult:
    success: bool
    time_s: float
    ticks: int
    start: tuple[float, float, float]
    path: list[tuple[float, float]] = field(default_factory=list)
    info: list[Any] = field(default_factory=list)  # what the policy reported per tick

    def to_dict(self) -> dict[str, Any]:
        return {
            "success": self.success,
            "time_s": self.time_s,
            "ticks": self.ticks,
            "start": list(self.start),
        }


class SimSession:
    """A connected sim robot with its vision. Use as a context manager."""

    def __init__(self, cfg: dict[str, Any], seed: int | None = None) -> None:
        self.cfg = cfg
        self.hw = open_hardware("sim", cfg, cfg["seed"] if seed is None else seed)
        if not isinstance(self.hw, SimControls):
            raise ConfigError("hardware backend 'sim' has no simulator controls")
        self.controls: SimControls = self.hw
        self.world = self.hw.world  # type: ignore[attr-defined]  # its config, camera models
        self.seg = Segmenter.from_config(cfg["vision"])
        self.limit = self.hw.drive.config.torque_limit_nm  # type: ignore[union-attr]
        self.period_s = self.hw.period_s

    def __enter__(self) -> SimSession:
        self.hw.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.hw.close()

    # -- one tick ---------------------------------------------------------------------
    def observe(self) -> Observation:
        images = {name: cam.read().image for name, cam in self.hw.cameras.items()}
        goal_w, ball_w = self.seg.find(images["wide"])
        goal_o, ball_o = self.seg.find(images["omni"])
        return Observation(
            Features.from_blobs(goal_w, goal_o),
            images,
            {"goal_wide": goal_w, "goal_omni": goal_o, "ball_wide": ball_w, "ball_omni": ball_o},
        )

    def act(self, left: float, right: float) -> None:
        """Normalised torques in [-1, 1] (clamped), as the hal peer scales them."""
        left = float(np.clip(left, -1.0, 1.0)) if math.isfinite(left) else 0.0
        right = float(np.clip(right, -1.0, 1.0)) if math.isfinite(right) else 0.0
        self.hw.drive.apply(left * self.limit, right * self.limit)  # type: ignore[union-attr]

    def advance(self) -> None:
        self.hw.advance()

    def place(self, x: float, y: float, yaw: float) -> None:
        """Start over from the world's initial state with the robot at (x, y, yaw)."""
        self.hw.drive.stop()  # type: ignore[union-attr]
        self.controls.restore_start()
        self.controls.place_robot(x, y, yaw)

    def pose(self) -> tuple[float, float, float]:
        r = self.controls.ground_truth()["robot"]
        return r["x"], r["y"], r["yaw"]

    def goal_xy(self) -> tuple[float, float]:
        g = self.controls.ground_truth()["goal"]
        return g["x"], g["y"]

    # -- targets and episodes --------------------------------------------------------
    def record_target(self, name: str, pose: tuple[float, float, float] | None = None) -> Target:
        """Place the robot at ``pose`` (or the named target pose) and read the vision."""
        pose = pose or target_pose(name, self.goal_xy())
        self.place(*pose)
        feats = self.observe().features
        return Target(name, feats, tuple(float(v) for v in pose))  # type: ignore[arg-type]

    def episode(
        self,
        policy: Policy,
        target: Target,
        start: tuple[float, float, float],
        *,
        max_s: float = 60.0,
        tol: float | None = None,
        keep: Callable[[], Any] | None = None,
    ) -> EpisodeResult:
        """Run ``policy`` from ``start`` until the target state is reached or ``max_s``
        of robot time pass. ``keep()`` is called each tick and its value kept."""
        from controller.task import DEFAULT_TOL

        tol = DEFAULT_TOL if tol is None else tol
        self.place(*start)
        res = EpisodeResult(False, 0.0, 0, start)
        max_ticks = round(max_s / self.period_s)
        for k in range(max_ticks + 1):
            obs = self.observe()
            x, y, _ = self.pose()
            res.path.append((x, y))
            if reached(obs.features, target.features, tol):
                res.success, res.ticks, res.time_s = True, k, k * self.period_s
                return res
            if k == max_ticks:
                break
            left, right = policy(obs.features, k)
            if keep is not None:
                res.info.append(keep())
            self.act(left, right)
            self.advance()
        res.ticks, res.time_s = max_ticks, max_ticks * self.period_s
        return res
