"""The stack end to end: real peers as processes on loopback, a real PyBullet world,
the MCAP log read back."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from controller import messages
from controller.config import load_config
from controller.run import run_stack
from hal.errors import ConfigError
from sim_backend.world import SimWorld, load_world

TICKS = 300
#: centroid tolerance, normalised image units (~1.5 px of the 64-px wide image)
TOL_UV = 0.025


def read_log(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """topic -> [(mcap sequence, decoded message)] in log order."""
    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with path.open("rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages(log_time_order=False):
            parsed = messages.split_key(channel.topic)
            assert parsed is not None, channel.topic
            out[parsed[1]].append((msg.sequence, messages.decode(parsed[1], msg.data)))
    return out


def run_once(tmp: Path, seed: int) -> tuple[Any, dict[str, list[tuple[int, Any]]]]:
    cfg = load_config(seed=seed)
    # Determinism is what is tested here, not the lockstep timeout: a loaded CI machine
    # must not turn a late command into a tick without one (tests/faults test that).
    cfg.hal.lockstep_timeout_s = 2.0
    record = tmp / f"run-{seed}.mcap"
    res = run_stack(cfg, seconds=TICKS * cfg.hal.period_s, record=record, progress=False)
    assert res.ok, res.exit_codes
    return cfg, read_log(record)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("pipeline")
    cfg, log_a = run_once(tmp, seed=3)
    again = tmp / "again"
    again.mkdir()
    _, log_b = run_once(again, seed=3)
    return {"cfg": cfg, "a": log_a, "b": log_b}


def test_every_channel_is_logged_and_lockstep_lost_nothing(runs: dict[str, Any]) -> None:
    log = runs["a"]
    for topic in (
        "camera/wide/image",
        "camera/omni/image",
        "vision/goal",
        "wheels/command",
        "wheels/state",
        "sim/pose",
        "clock",
    ):
        assert len(log[topic]) == TICKS, (topic, len(log[topic]))
    for topic in (
        "camera/wide/image",
        "camera/omni/image",
        "vision/goal",
        "wheels/command",
        "clock",
    ):
        assert [seq for seq, _ in log[topic]] == list(range(TICKS)), topic
    assert [m.tick for _, m in log["wheels/command"]] == list(range(TICKS))
    assert {m.source for _, m in log["wheels/command"]} == {"explorer"}


def test_the_robot_moved(runs: dict[str, Any]) -> None:
    poses = [(m.robot.x, m.robot.y) for _, m in runs["a"]["sim/pose"]]
    travelled = sum(math.dist(a, b) for a, b in zip(poses, poses[1:], strict=False))
    assert travelled > 0.3, travelled


def test_same_seed_same_poses(runs: dict[str, Any]) -> None:
    pa = [(m.robot.x, m.robot.y, m.robot.yaw, m.ball.x, m.ball.y) for _, m in runs["a"]["sim/pose"]]
    pb = [(m.robot.x, m.robot.y, m.robot.yaw, m.ball.x, m.ball.y) for _, m in runs["b"]["sim/pose"]]
    assert pa == pb


def test_logged_vision_agrees_with_ground_truth_projection(runs: dict[str, Any]) -> None:
    """Re-place robot and ball at logged poses in a fresh world and compare the logged
    centroids with the projection of the goal's visible part (segmentation mask)."""
    cfg, log = runs["cfg"], runs["a"]
    poses = {m.tick: m for _, m in log["sim/pose"]}
    vision = {m.tick: m for _, m in log["vision/goal"]}
    world = SimWorld(load_world(None), cfg.seed)
    compared = defaultdict(int)
    with world:
        for tick in range(0, TICKS, 10):
            p = poses[tick]
            try:
                world.place_robot(p.robot.x, p.robot.y, p.robot.yaw)
                world.place_ball(p.ball.x, p.ball.y)
            except ConfigError:  # against a wall: place() keeps clear of walls
                continue
            truth = world.ground_truth(vision=True)["vision"]
            for cam in messages.CAMERAS:
                seen, gt = getattr(vision[tick], f"goal_{cam}"), truth[cam]
                big = gt["visible"] and gt["area_px"] >= 6
                if big:
                    assert seen.visible, (tick, cam, gt)
                    assert abs(seen.u - gt["u"]) < TOL_UV and abs(seen.v - gt["v"]) < TOL_UV, (
                        tick,
                        cam,
                        seen,
                        gt,
                    )
                    compared[cam] += 1
                if not gt["visible"]:
                    assert not seen.visible, (tick, cam)
    assert sum(compared.values()) >= 5, compared
