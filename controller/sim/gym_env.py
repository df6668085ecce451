"""A Gymnasium environment over the simulator: the paper's navigation task, for
users' own baselines on the same robot, cameras and vision.

Observation ``"features"`` (default): float32 [visible_w, u_w, v_w, visible_o, u_o,
v_o], the goal as the vision peer reports it (u, v in [0, 1], zero where not seen).
Observation ``"image"``: ``{"wide": H x W x 3 uint8, "omni": ...}``. Action:
normalised wheel torques (left, right) in [-1, 1]^2. Reward 1 on the step that
completes *reached and held*: the target state's tolerance kept without a break for
``hold_s`` of robot time (default the config's ``task.hold_s``, 2 s; 0: the first
observation within it, the old one-tick test), then terminated; else 0; truncated
after ``max_s`` of robot time. ``info`` says ``in_tolerance`` (this observation's
one-tick test), ``reached_s`` (the first such observation, None before) and
``held_s`` (the longest unbroken span so far). Episodes start far from the goal facing away from it (paper 3.2), from
the ``reset`` seed, or at ``options["pose"] = (x, y, yaw)``.

    env = gymnasium.make("Strata/Nav-v0")      # or StrataNavEnv(...)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from controller.config import StrataConfig, load_config
from controller.sim.episodes import Episode
from controller.sim.session import SimSession
from controller.task import DEFAULT_TOL, Target, far_start


class StrataNavEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        cfg: StrataConfig | Mapping[str, Any] | None = None,
        *,
        obs: str = "features",
        target: str | Target = "front",
        max_s: float = 60.0,
        tol: float = DEFAULT_TOL,
        render_mode: str | None = None,
        hold_s: float | None = None,
    ) -> None:
        if obs not in ("features", "image"):
            raise ValueError(f"obs must be 'features' or 'image', got {obs!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        # a plain nested dict (gymnasium.make's kwargs) is merged over the defaults
        self.cfg = cfg if isinstance(cfg, StrataConfig) else load_config(overrides=cfg)
        self.obs_kind, self.max_s, self.tol, self.render_mode = (
            obs,
            float(max_s),
            float(tol),
            render_mode,
        )
        self.hold_s = self.cfg.task.hold_s if hold_s is None else float(hold_s)
        if not self.hold_s >= 0.0:  # (an episode shorter than hold_s never succeeds)
            raise ValueError(f"hold_s must be >= 0 s, got {hold_s!r}")
        self.sim = SimSession(self.cfg).__enter__()
        self.target = target if isinstance(target, Target) else self.sim.record_target(target)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        if obs == "features":
            self.observation_space = spaces.Box(0.0, 1.0, shape=(6,), dtype=np.float32)
        else:
            models = self.sim.world.camera_models()
            self.observation_space = spaces.Dict(
                {
                    name: spaces.Box(0, 255, shape=(m.height, m.width, 3), dtype=np.uint8)
                    for name, m in models.items()
                }
            )
        self._ep: Episode | None = None
        self._last: Any = None
        f = self.sim.world.cfg.field
        self._field = (f.length_m, f.width_m)

    def _observe(self) -> Any:
        assert self._ep is not None
        self._last = self._ep.observe()
        if self.obs_kind == "features":
            return self._last.features.as_vector()
        return {k: v.copy() for k, v in self._last.images.items()}

    def _info(self) -> dict[str, Any]:
        x, y, yaw = self.sim.pose()
        ep, p = self._ep, self.sim.period_s
        ticks = ep.ticks if ep is not None else 0
        first = ep.judge.first_reach if ep is not None else None
        return {
            "pose": (x, y, yaw),
            "time_s": ticks * p,
            "in_tolerance": bool(ep is not None and ep.in_tolerance),
            "reached_s": None if first is None else first * p,
            "held_s": ep.judge.best_ticks * p if ep is not None else 0.0,
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        pose = (options or {}).get("pose")
        if pose is None:
            pose = far_start(self.np_random, *self._field, goal_xy=self.sim.goal_xy())
        self._ep = Episode(
            self.sim, target=self.target, tol=self.tol, start=pose, hold_s=self.hold_s
        )
        return self._observe(), self._info()

    def step(self, action: Any):
        if self._ep is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64).reshape(2)
        self._ep.step(float(a[0]), float(a[1]))
        obs = self._observe()
        done = self._ep.done
        truncated = (not done) and self._ep.ticks * self.sim.period_s >= self.max_s
        return obs, 1.0 if done else 0.0, done, truncated, self._info()

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._last is None:
            return None
        wide, omni = self._last.images["wide"], self._last.images["omni"]
        h = max(wide.shape[0], omni.shape[0])
        pad = [np.pad(im, ((0, h - im.shape[0]), (0, 0), (0, 0))) for im in (wide, omni)]
        return np.hstack(pad)

    def close(self) -> None:
        if getattr(self, "sim", None) is not None:
            self.sim.__exit__(None, None, None)
            self.sim = None  # type: ignore[assignment]


def register() -> None:
    """Register ``Strata/Nav-v0`` with Gymnasium, once: the ``gymnasium.envs`` entry
    point in pyproject.toml. Gymnasium 1.x calls no entry points, so importing this
    module (or ``gymnasium.make("<this module>:Strata/Nav-v0")``) still registers."""
    if "Strata/Nav-v0" not in gym.registry:
        gym.register(id="Strata/Nav-v0", entry_point=f"{__name__}:StrataNavEnv")


register()
