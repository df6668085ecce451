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


def test_at_the_target_pose_it_is_reached_at_once_and_held_after_hold_s(env: StrataNavEnv) -> None:
    obs, info = env.reset(options={"pose": env.target.pose})
    assert obs[0] == 1.0 or obs[3] == 1.0  # the goal is seen at the target
    assert info["in_tolerance"] and info["reached_s"] == 0.0  # the one-tick test at once
    hold_ticks = round(env.hold_s / env.sim.period_s)
    assert env.hold_s == 2.0 and hold_ticks == 60  # the config's task.hold_s
    rewards = []
    for _ in range(hold_ticks):  # standing still at the target: held once 2 s have passed
        _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        rewards.append(reward)
        assert not truncated
        if terminated:
            break
    assert terminated and rewards == [0.0] * (hold_ticks - 1) + [1.0]
    assert info["held_s"] == pytest.approx(2.0) and info["reached_s"] == 0.0


def test_hold_s_zero_is_the_one_tick_test() -> None:
    e = StrataNavEnv(max_s=2.0, hold_s=0.0)
    try:
        e.reset(options={"pose": e.target.pose})
        _, reward, terminated, truncated, _ = e.step(np.zeros(2, np.float32))
        assert terminated and reward == 1.0 and not truncated
        with pytest.raises(ValueError, match="hold_s"):
            StrataNavEnv(max_s=2.0, hold_s=-1.0)
    finally:
        e.close()


def test_episode_truncates_far_away(env: StrataNavEnv) -> None:
    env.reset(seed=1)
    steps, truncated = 0, False
    while not truncated:
        _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        steps += 1
        assert not terminated and reward == 0.0
    assert info["time_s"] == pytest.approx(5.0, abs=env.sim.period_s)
