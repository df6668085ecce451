"""The paper's experiment on the robot's path, end to end, as docs/deploy.md's runbook
runs it, on the emulated ODrive (``--backend can --can-interface virtual``, the
simulated robot as the plant):

1. the robot placed at the target (the world's fixed start: what placing by hand is
   on the simulator), hal + vision up and nothing driving: ``strata target record``;
2. random exploration in two runs (a battery change between them), each its own log;
3. ``strata train`` from both logs; an upper-layer exploration over that hierarchy;
   ``strata train`` from all three logs: layers 0 and 1;
4. ``strata run --task`` from a start near the target: reached.

The start is near the target on purpose: at the target's spot (2.5 m in front of the
goal, facing it), turned 90 degrees away, so the wide camera does not see the goal and
the robot must turn to it. With a minute or two of exploration a bottom layer turns to
the goal reliably (measured: from 45 to 120 degrees away, 0.3-0.7 s, with hierarchies
from 4 min of exploration on the CAN path and on the simulator); it does not yet
drive reliably to a target 0.3-0.8 m away (0 of 7 such starts to "front").

The config makes the emulation robust on a loaded machine (at a load of 20 on 2 cores
the emulated ODrive's heartbeats came > 0.3 s late and faulted the drive): the
lockstep waits up to 3 s for a command, heartbeats and encoders may be 3 s late. On a
real robot these stay at their defaults.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.config import load_config
from controller.learning import load
from controller.mcaplog.reader import iter_decoded
from controller.run import PACKAGE_ROOT, mesh, peer_env, spawn_peer, stop_peer
from controller.task import load_targets

pytestmark = pytest.mark.slow  # five runs of the whole stack through CAN: ~2-4 min on 2 cores

#: the target's pose: 2.5 m in front of the goal (its face at x = 4.45), facing it
TARGET = (1.95, 0.0, 0.0)
ROBUST = """
[hal]
lockstep_timeout_s = 3.0
[hal.drive]
command_timeout_s = 1.0
[can]
heartbeat_missing_periods = 30.0
encoder_timeout_s = 3.0
emulator_watchdog_s = 3.0
"""


def _world(d: Path, name: str, pose: tuple[float, float, float]) -> Path:
    w = d / f"{name}-world.toml"
    w.write_text(f'[start]\nmode = "fixed"\nrobot = [{pose[0]}, {pose[1]}, {pose[2]}]\n')
    return w


def _config(d: Path, name: str, world: Path | None, robust: bool = True) -> Path:
    c = d / f"{name}.toml"
    c.write_text((ROBUST if robust else "") + (f'[sim]\nworld = "{world}"\n' if world else ""))
    return c


def _strata(
    *args: str, env: dict[str, str], timeout: float = 600
) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(
        [sys.executable, "-m", "controller", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=PACKAGE_ROOT,
    )
    assert r.returncode == 0, f"strata {' '.join(args)}:\n{r.stderr[-3000:]}"
    return r


def _events(log: Path) -> list[tuple[str, int, dict]]:
    return [
        (m.message.kind, int(m.message.tick), json.loads(m.message.detail_json))
        for m in iter_decoded(log, topics=["strata/r0/learner/events"])
    ]


def test_record_explore_train_and_reach_on_the_emulated_odrive(tmp_path: Path) -> None:
    env = peer_env()
    env["XDG_DATA_HOME"] = str(tmp_path / "xdg")  # the default targets file goes here
    can = ("--backend", "can", "--can-interface", "virtual", "-q")
    t0 = time.monotonic()
    times = {}

    # 1. placed at the target: hal and vision up (the robot's units), nothing driving
    cfg = load_config(str(_config(tmp_path, "rec", _world(tmp_path, "rec", TARGET), False)))
    cfg.hal.backend = "can"
    cfg.can.update(interface="virtual", emulate=True)
    rc = tmp_path / "rec-run.json"
    rc.write_text(json.dumps(cfg.to_dict()))
    buses = mesh(["hal", "vision", "cli"])
    peers = [
        spawn_peer("vision", rc, buses["vision"], tmp_path / "rec-vision.log"),
        spawn_peer("hal", rc, buses["hal"], tmp_path / "rec-hal.log"),
    ]
    try:
        connect = ",".join(buses["cli"].connect)
        r = _strata("target", "record", "far_rec", "--connect", connect, "--wait", "60", env=env)
    finally:
        for p in peers:
            stop_peer(p)
    path = tmp_path / "xdg" / "strata" / "targets-r0.json"
    assert r.stdout.strip() == str(path)
    (target,) = load_targets(path)
    assert target.features.wide is not None and target.features.omni is not None
    assert target.pose is not None and abs(target.pose[0] - TARGET[0]) < 0.01
    times["record"] = time.monotonic() - t0

    # 2. random exploration, two runs (two batteries), each with its own seed and log
    explore = _config(tmp_path, "explore", None)
    logs = []
    for seed in (1, 2):
        log = tmp_path / f"explore0-{seed}.mcap"
        _strata("run", *can, "--config", str(explore), "--seed", str(seed), "--explore", "60",
                "--record", str(log), env=env)  # fmt: skip
        logs.append(log)
    times["explore0"] = time.monotonic() - t0

    # 3. the bottom layer from both, an upper exploration over it, both layers from all
    h0, h1 = tmp_path / "h0.npz", tmp_path / "h1.npz"
    r = _strata("train", "--log", *map(str, logs), "-o", str(h0), env=env)
    assert "random exploration, 1800 frames" in r.stderr
    assert load(h0).layers[0].n_modules >= 2
    up = tmp_path / "explore1.mcap"
    _strata("run", *can, "--config", str(explore), "--seed", "3", "--explore", "30",
            "--level", "1", "--hierarchy", str(h0), "--record", str(up), env=env)  # fmt: skip
    # the log says first which hierarchy it loaded, then what it explored over
    kinds = [k for k, _, _ in _events(up) if k != "hierarchy_loaded"]
    assert kinds[0] == "explore_start" and "explore_step" in kinds
    r = _strata("train", "--log", *map(str, logs), str(up), "-o", str(h1), env=env)
    assert "exploration of layer 1" in r.stderr
    h = load(h1)
    assert len(h.layers) == 2
    times["train"] = time.monotonic() - t0

    # 4. the task from a start near the target: turned 90 degrees away from the goal
    start = (TARGET[0], TARGET[1], 90.0)
    task_cfg = _config(tmp_path, "task", _world(tmp_path, "task", start))
    task_log = tmp_path / "task.mcap"
    _strata("run", *can, "--config", str(task_cfg), "--explore", "10", "--task", "far_rec",
            "--hierarchy", str(h1), "--record", str(task_log), env=env)  # fmt: skip
    ev = [e for e in _events(task_log) if e[0] != "hierarchy_loaded"]  # what it ran with
    kinds = [k for k, _, _ in ev]
    assert kinds[0] == "task_start", kinds
    assert "reached" in kinds, ev[-1]
    assert "goal_lost" not in kinds
    reached = next(d for k, _, d in ev if k == "reached")
    assert reached["tick"] > 0 and reached["target"] == "far_rec"  # not there at the start
    # reached and held (task.hold_s, 2 s): the hold law drives from the first reach on,
    # the strategy only where the servo cannot (a re-approach)
    assert "held" in kinds, ev[-1]
    held = next(d for k, _, d in ev if k == "held")
    assert held["hold_s"] == pytest.approx(2.0) and held["tick"] >= reached["tick"] + 60
    sources = [
        m.message.source
        for m in iter_decoded(task_log, topics=["strata/r0/wheels/command"])
        if int(m.message.tick) > reached["tick"]
    ]
    assert sources and "task:hold" in sources
    assert set(sources) <= {"task:hold"} | {f"task:L{lv}" for lv in range(len(h.layers))}
    times["task"] = time.monotonic() - t0
    print(
        f"loop: {json.dumps({k: round(v) for k, v in times.items()})} s; reached {reached}; held {held}"
    )
