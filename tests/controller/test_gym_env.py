"""The Gymnasium environment passes Gymnasium's own checker and does the task."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from controller.sim.gym_env import StrataNavEnv


@pytest.fixture(scope="module")
def env():
    e = StrataNavEnv(max_s=5.0)
    yield e
    e.close()


def test_check_env_features(env: StrataNavEnv) -> None:
    check_env(env, skip_render_check=True)


def test_check_env_images_through_gymnasium_make() -> None:
    e = gymnasium.make("Strata/Nav-v0", obs="image", max_s=2.0, render_mode="rgb_array")
    try:
        check_env(e.unwrapped)
        e.reset(seed=0)
        frame = e.render()
        assert frame.dtype == np.uint8 and frame.ndim == 3
    finally:
        e.close()


def test_start_is_far_and_facing_away(env: StrataNavEnv) -> None:
    gx, gy = env.sim.goal_xy()
    for seed in range(5):
        _, info = env.reset(seed=seed)
        x, y, yaw = info["pose"]
        assert np.hypot(x - gx, y - gy) >= 5.0
        away = np.arctan2(y - gy, x - gx)
        assert abs((yaw - away + np.pi) % (2 * np.pi) - np.pi) <= np.pi / 4 + 1e-9


def test_reset_at_target_pose_reaches_at_once_and_rewards(env: StrataNavEnv) -> None:
    obs, _ = env.reset(options={"pose": env.target.pose})
    assert obs[0] == 1.0 or obs[3] == 1.0  # the goal is seen at the target
    _, reward, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
    assert terminated and reward == 1.0 and not truncated


def test_episode_truncates_far_away(env: StrataNavEnv) -> None:
    env.reset(seed=1)
    steps, truncated = 0, False
    while not truncated:
        _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        steps += 1
        assert not terminated and reward == 0.0
    assert info["time_s"] == pytest.approx(5.0, abs=env.sim.period_s)
