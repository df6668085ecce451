"""The one episode loop gives what the hand-written loops it replaced gave, tick for
tick (the same observations in the same order, so the same random draws), and the
field read from the world config is the simulator's."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from controller.config import load_config
from controller.field import FieldGeometry, field_geometry, load_field
from controller.learning.agents import RandomHold
from controller.learning.transitions import FeatureFrame
from controller.sim import SimSession, run_episode
from controller.task import Features, reached
from controller.training.simulator import random_frames

TICKS = 90


@pytest.fixture(scope="module")
def cfg() -> dict[str, Any]:
    return load_config(seed=4)


def _views(frames: list[FeatureFrame]) -> list[Any]:
    return [(f.views, f.torques) for f in frames]


def test_random_motion_is_the_old_loop_tick_for_tick(cfg: dict[str, Any]) -> None:
    ex = cfg.explorer
    with SimSession(cfg, 4) as sim:  # the loop random_frames had before run_episode
        walk = RandomHold(4, sim.period_s, ex.hold_min_s, ex.hold_max_s)
        old: list[FeatureFrame] = []
        for k in range(TICKS):
            feats = sim.observe().features
            left, right = walk.act(k)
            old.append(FeatureFrame(feats.views(), (left, right), sim.period_s))
            sim.act(left, right)
            sim.advance()
        old_pose = sim.pose()
    with SimSession(cfg, 4) as sim:
        new = random_frames(sim, cfg, 4, TICKS)
        assert sim.pose() == old_pose
    assert _views(new) == _views(old)
    assert len({f.torques for f in new}) > 1  # it moved: the comparison means something


def test_an_episode_to_a_target_is_the_old_loop(cfg: dict[str, Any]) -> None:
    def policy(feats: Features, k: int) -> tuple[float, float]:
        return (0.6, 0.2) if feats.visible else (-0.4, 0.4)

    start = (-2.5, 1.0, 2.8)
    with SimSession(cfg) as sim:  # SimSession.episode as it was
        target = sim.record_target("front")
        sim.place(*start)
        max_ticks, path, ticks, seen = TICKS, [], TICKS, []
        for k in range(max_ticks + 1):
            obs = sim.observe()
            seen.append(obs.features)
            x, y, _ = sim.pose()
            path.append((x, y))
            if reached(obs.features, target.features):
                ticks = k
                break
            if k == max_ticks:
                break
            sim.act(*policy(obs.features, k))
            sim.advance()
    with SimSession(cfg) as sim:
        target2 = sim.record_target("front")
        got: list[Features] = []

        def watched(feats: Features, k: int) -> tuple[float, float]:
            got.append(feats)
            return policy(feats, k)

        res = run_episode(
            sim, watched, max_ticks=TICKS, target=target2, start=start, track_path=True
        )
    assert target2 == target
    assert res.path == path and res.ticks == ticks and not res.success
    assert got == seen[: len(got)] and len(got) == TICKS  # no policy call after the last tick
    assert res.time_s == pytest.approx(TICKS * cfg.hal.period_s)


def test_the_field_from_the_world_config_is_the_simulators(cfg: dict[str, Any]) -> None:
    geo = load_field(cfg)
    with SimSession(cfg) as sim:
        f = sim.world.cfg.field
        assert geo.size == (f.length_m, f.width_m)
        assert geo.goal_xy == sim.goal_xy()
        assert geo.goal_width_m == sim.world.cfg.goal.width_m


def test_a_bad_world_file_draws_without_the_field(tmp_path: Any) -> None:
    cfg = load_config()
    cfg.sim.world = str(tmp_path / "gone.toml")
    assert field_geometry(cfg) is None
    assert isinstance(field_geometry(load_config()), FieldGeometry)


def test_the_log_plot_takes_the_runs_grid() -> None:
    from controller.mcaplog.plot import bottom_grid, state_to_image

    cfg = load_config().to_dict()  # as the log's strata.run record holds it
    assert bottom_grid(cfg) == (9, ("wide", "omni"))
    cfg["learning"] = {"bottom": {"grid_n": 5, "cameras": ["omni"]}}
    assert bottom_grid(cfg) == (5, ("omni",))
    assert state_to_image(24, 5, ("omni",)) == ("omni", 1.0, 1.0)
    assert state_to_image(6, 5, ("omni",)) == ("omni", 0.25, 0.25)
    cfg["learning"] = {"bottom": {"grid_n": "fine"}}  # unusable: the learner's default
    assert bottom_grid(cfg) == (9, ("wide", "omni"))
    assert np.isclose(state_to_image(80)[1], 1.0)
