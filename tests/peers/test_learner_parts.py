"""The learner peer's parts in process: which agent a mode gets, the start pose, and
the no-vision watchdog."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from controller.config import learning_config, load_config
from controller.learning import Hierarchy, LearningError
from controller.learning.agents import Idle, RandomExplorer
from controller.peers import learner_parts as parts
from controller.peers.learner_peer import LearnerOptions
from controller.task import Features, Target, save_targets
from hal.errors import ConfigError


@pytest.fixture
def setup() -> tuple[dict, object, Hierarchy]:
    cfg = load_config(seed=2)
    lcfg = learning_config(cfg)
    return cfg, lcfg, Hierarchy(lcfg)


def test_each_mode_gets_its_agent_and_a_bad_request_is_refused(setup, tmp_path: Path) -> None:
    cfg, lcfg, h = setup
    agent, start = parts.make_agent(cfg, lcfg, h, LearnerOptions())
    assert isinstance(agent, RandomExplorer) and start is None
    assert isinstance(parts.make_agent(cfg, lcfg, h, LearnerOptions(mode="build"))[0], Idle)
    with pytest.raises(ConfigError, match="explore, refine, task, build"):
        parts.make_agent(cfg, lcfg, h, LearnerOptions(mode="dance"))
    with pytest.raises(LearningError, match="needs layers 0..1"):
        parts.make_agent(cfg, lcfg, h, LearnerOptions(level=2))
    with pytest.raises(ConfigError, match="--targets"):
        parts.make_agent(cfg, lcfg, h, LearnerOptions(mode="task"))
    f = tmp_path / "targets.json"
    save_targets(f, [Target("front", Features(None, (0.4, 0.6)))])
    with pytest.raises(ConfigError, match="known: front"):
        parts.make_agent(cfg, lcfg, h, LearnerOptions(mode="task", targets=str(f), target="x"))
    save_targets(f, [Target("front", Features(None, None))])
    with pytest.raises(ConfigError, match="no camera sees the goal"):
        parts.make_agent(cfg, lcfg, h, LearnerOptions(mode="task", targets=str(f)))


def test_the_start_pose_is_three_finite_numbers() -> None:
    assert parts.parse_pose("1.5,-0.2,3.14") == (1.5, -0.2, 3.14)
    for bad in ("1,2", "a,b,c", "1,2,nan", "1,2,inf"):
        with pytest.raises(ConfigError, match="--start"):
            parts.parse_pose(bad)


def test_the_watchdog_commands_zero_once_vision_is_gone_and_stops_when_it_is_back() -> None:
    lock, stop = threading.Lock(), threading.Event()
    dog = parts.VisionWatchdog(0.2, lock, stop)
    calls: list[int] = []
    t = threading.Thread(target=dog.run, args=(calls.append,), daemon=True)
    t.start()
    try:
        time.sleep(0.4)
        assert calls == []  # no vision yet at all: nothing to stand in for
        with lock:
            dog.seen(7)
        time.sleep(0.1)
        assert calls == []  # within the timeout
        deadline = time.monotonic() + 5
        while not calls and time.monotonic() < deadline:
            time.sleep(0.02)
        assert calls and set(calls) == {8} and dog.blind  # the tick after the last seen
        with lock:
            dog.seen(8)
        assert not dog.blind
        n = len(calls)
        time.sleep(0.1)
        assert len(calls) <= n + 1  # at most the check already under way
    finally:
        stop.set()
        t.join(5)
