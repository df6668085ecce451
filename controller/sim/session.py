"""The simulator and the vision in one process, no bus: for what needs many
episodes fast (``strata evaluate``, ``strata train-sim``, the Gymnasium environment)
and for recording target states; episodes run on it with
:func:`controller.sim.episodes.run_episode`. The same hardware backend, the same segmentation and the same
command scaling as the peers, so what is measured here is what the stack does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.config import StrataConfig
from controller.task import Features, Target, target_pose
from controller.vision.segment import Segmenter
from hal.errors import ConfigError
from hal.hardware import SimControls
from hal.registry import open_hardware


@dataclass
class Observation:
    features: Features
    images: dict[str, np.ndarray]
    blobs: dict[str, Any]


class SimSession:
    """A connected sim robot with its vision. Use as a context manager."""

    def __init__(self, cfg: StrataConfig, seed: int | None = None) -> None:
        self.cfg = cfg
        self.hw = open_hardware("sim", cfg, cfg.seed if seed is None else seed)
        if not isinstance(self.hw, SimControls):
            raise ConfigError("hardware backend 'sim' has no simulator controls")
        self.controls: SimControls = self.hw
        self.world = self.hw.world  # type: ignore[attr-defined]  # its config, camera models
        self.seg = Segmenter.from_config(cfg.vision)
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

    # -- targets -----------------------------------------------------------------------
    def record_target(self, name: str, pose: tuple[float, float, float] | None = None) -> Target:
        """Place the robot at ``pose`` (or the named target pose) and read the vision."""
        pose = pose or target_pose(name, self.goal_xy())
        self.place(*pose)
        feats = self.observe().features
        return Target(name, feats, tuple(float(v) for v in pose))  # type: ignore[arg-type]
