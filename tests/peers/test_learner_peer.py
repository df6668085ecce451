"""The learner peer as a process on loopback: lockstep answers, and no vision = no motion."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from controller import messages
from controller.bus import BusOptions, Node, free_port, loopback_endpoint
from controller.config import load_config
from controller.learning.transition_store import load_transitions
from controller.run import peer_env
from tests.util import wait_until

pytestmark = pytest.mark.timeout(60)


def _vision(tick: int) -> Any:
    m = messages.VisionGoal(tick=tick, stamp_ns=time.time_ns())
    m.goal_omni.visible, m.goal_omni.u, m.goal_omni.v, m.goal_omni.area_px = True, 0.3, 0.6, 40.0
    return m


@pytest.fixture
def learner(tmp_path: Path) -> Any:
    cfg = load_config(seed=5)
    run_cfg = tmp_path / "cfg.json"
    run_cfg.write_text(json.dumps(cfg.to_dict()))
    mine, theirs = loopback_endpoint(free_port()), loopback_endpoint(free_port())
    log_path = tmp_path / "learner.log"
    with log_path.open("wb") as fh:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "controller",
                "node",
                "learner",
                "--run-config",
                str(run_cfg),
                "--listen",
                theirs,
                "--connect",
                mine,
                "--mode",
                "explore",
                "--level",
                "0",
                "--vision-timeout",
                "0.3",
                "--data-out",
                str(tmp_path / "d.npz"),
            ],
            stdout=fh,
            stderr=subprocess.STDOUT,
            env=peer_env(),
        )
    node = Node("test", cfg.robot.id, BusOptions([mine], [theirs]))
    try:
        with node:
            yield node, proc, log_path, tmp_path
    finally:
        proc.terminate()
        proc.wait(10)


def test_answers_every_tick_then_stops_when_vision_dies(learner: Any) -> None:
    node, proc, log_path, tmp = learner
    got: list[Any] = []
    node.subscribe("wheels/command", lambda m, s, t: got.append(m))
    assert not node.wait_for_peers(["learner"], 20.0), log_path.read_text()
    time.sleep(0.3)
    pub = node.publisher("vision/goal")
    for k in range(10):  # lockstep: one command per vision tick, that tick's number
        pub.put(_vision(k), seq=k)
        assert wait_until(lambda k=k: any(c.tick == k for c in got), 5.0)
    answers = [c for c in got if c.source == "explore0"]
    assert [c.tick for c in answers] == list(range(10))
    assert any(abs(c.left) > 0 or abs(c.right) > 0 for c in answers)  # random torques move
    # vision dies: after the timeout the peer commands zero torques and says why
    assert wait_until(lambda: any(c.source == "learner:no-vision" for c in got), 3.0)
    blind = [c for c in got if c.source == "learner:no-vision"]
    assert all(c.left == 0.0 and c.right == 0.0 and c.tick == 10 for c in blind)
    assert "no vision" in log_path.read_text()
    # the phase's data are written at the end (SIGINT, as strata run stops it)
    proc.send_signal(2)
    assert proc.wait(15) == 0
    tr = load_transitions(tmp / "d.npz")
    assert len(tr) >= 1  # 10 frames of one held torque and one state: at least one transition
