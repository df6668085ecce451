"""``strata stop``: the hal peer on the CAN backend (emulated ODrive, plain motor plant:
the real robot's wall-clock path) stops the wheels the moment the query comes, refuses
torque from then on, shows why on wheels/state, and ``strata rearm`` undoes it."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from controller import messages
from controller.bus import BusOptions, Node
from controller.config import load_config
from controller.peers.hal_io import OPERATOR_STOP
from controller.run import PACKAGE_ROOT, mesh, peer_env, spawn_peer, stop_peer
from tests.util import wait_until


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "controller", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
    )


def test_operator_stop_zeroes_the_wheels_within_a_period_until_rearmed(tmp_path: Path) -> None:
    cfg = load_config(seed=0)
    cfg.hal.backend = "can"
    cfg.can.update(interface="virtual", emulate=True, emulate_plant="motor")
    rc = tmp_path / "run-config.json"
    rc.write_text(json.dumps(cfg.to_dict()))
    buses = mesh(["hal", "test"])
    hal = spawn_peer("hal", rc, buses["hal"], tmp_path / "hal.log")
    states: list[Any] = []
    try:
        with Node("controller", "r0", BusOptions([], buses["test"].connect)) as node:
            pub = node.publisher("wheels/command")

            def on_clock(msg: Any, seq: int, stamp: int) -> None:  # drive forward every tick
                k, now = int(msg.tick), time.time_ns()
                cmd = messages.WheelCommand(tick=k, stamp_ns=now, left=0.5, right=0.5, source="t")
                pub.put(cmd, seq=k, stamp_ns=now)

            node.subscribe("clock", on_clock)
            node.subscribe("wheels/state", lambda m, s, t: states.append(m))
            assert wait_until(lambda: any(m.engaged and m.left.torque_nm > 0 for m in states), 30)

            t0 = time.monotonic()
            replies = list(node.session.get(node.key("wheels/stop"), timeout=5.0))
            round_trip_s = time.monotonic() - t0
            (ans,) = [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
            assert ans["health"] == "fault" and ans["fault"] == OPERATOR_STOP
            stop_tick = int(ans["tick"])
            # the tick after the one running at the stop is stopped: within one period
            assert wait_until(lambda: any(m.tick > stop_tick for m in states), 5)
            after = [m for m in states if m.tick > stop_tick]
            assert all(m.health == "fault" and m.fault == OPERATOR_STOP for m in after)
            assert all(m.left.torque_nm == 0 == m.right.torque_nm for m in after)
            assert not any(m.engaged for m in after)
            period_s = float(cfg.hal.period_s)
            print(
                f"stop query round trip {round_trip_s * 1e3:.1f} ms (period {period_s * 1e3:.1f})"
            )
            assert round_trip_s < 1.0  # generous for a loaded CI machine; figure printed

            # commands keep coming and stay refused until rearm
            n = len(states)
            assert wait_until(lambda: len(states) > n + 10, 5)
            assert all(m.health == "fault" for m in states[n:])

            r = _cli("stop", "--connect", buses["test"].connect[0])
            assert r.returncode == 0 and "wheels stopped at tick" in r.stdout, r.stderr
            r = _cli("rearm", "--connect", buses["test"].connect[0])
            assert r.returncode == 0 and "drive: ready" in r.stdout, r.stderr
            n = len(states)
            assert wait_until(
                lambda: any(m.engaged and m.left.torque_nm > 0 for m in states[n:]), 10
            )
    finally:
        stop_peer(hal)
    assert hal.proc.returncode == 0, hal.tail()
    assert "operator stop at tick" in hal.log_path.read_text()


def test_stop_with_no_hal_says_the_wheels_may_still_move(tmp_path: Path) -> None:
    buses = mesh(["lonely"])
    with Node("lonely", "r0", buses["lonely"]):
        r = _cli("stop", "--connect", buses["lonely"].listen[0], "--timeout", "1")
    assert r.returncode == 1 and "THE WHEELS MAY STILL MOVE" in r.stderr
