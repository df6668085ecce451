"""The hal takes commands only from its own robot's exact key, fresh, of the right
type, one per tick: a real ``strata node hal`` (PyBullet world, the loopback default
bus, no keys) and a probe peer that commands every tick with a known torque while
also sending, for the same tick, commands on wildcard keys, with a 10 s old stamp,
VisionGoal and WheelState bytes on wheels/command, and a sim/place query of deeply
nested JSON. Only the probe's good commands move the wheels; every other is counted
by reason in the hal's exit report."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from controller import messages as m
from controller.bus import BusOptions, Node, free_port, loopback_endpoint, parse_exit_reports
from controller.run import peer_env
from tests.security.conftest import ROOT, wait_until

TICKS = 40
GOOD, BAD = 0.25, 1.0
WILD = ("strata/**", "strata/*/wheels/command", "strata/r0/**", "strata/r0/wheels/*", "**")


def test_wrong_keys_old_stamps_and_other_types_are_dropped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Zenoh's flood cap (controller/bus.py flood_caps) would thin out the puts this
    # test makes back to back from one link; it tests the checks behind it.
    monkeypatch.setenv("STRATA_FLOOD_CAP_HZ", "0")
    hal_end, probe_end = (loopback_endpoint(free_port()) for _ in range(2))
    log = tmp_path / "hal.log"
    with log.open("wb") as fh:
        hal = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "controller",
                "node",
                "hal",
                "--listen",
                hal_end,
                "--connect",
                probe_end,
                "--ticks",
                str(TICKS),
                "--wait-for",
                "probe",
            ],
            stdout=fh,
            stderr=subprocess.STDOUT,
            env=peer_env(),
            cwd=ROOT,
        )
    torques: set[float] = set()
    lock = threading.Lock()
    place: list[Any] = []
    probe = Node("probe", "r0", BusOptions([probe_end], [hal_end], ""))
    try:
        with probe:
            pub = probe.publisher("wheels/command")
            s = probe.session
            key, tag = m.key("r0", "wheels/command"), m.type_tag(m.WheelCommand)

            def on_clock(msg: Any, seq: int, stamp: int) -> None:
                k, now = int(msg.tick), time.time_ns()
                bad = m.encode(m.WheelCommand(tick=k, left=BAD, right=BAD, source="bad"))
                for w in WILD:
                    s.put(w, bad, attachment=m.pack_envelope(k, now, tag))
                s.put(key, bad, attachment=m.pack_envelope(k, now - 10**10, tag))  # 10 s old
                goal = m.encode(m.VisionGoal(tick=k))
                s.put(key, goal, attachment=m.pack_envelope(k, now))  # untyped
                s.put(key, goal, attachment=m.pack_envelope(k, now, m.type_tag(m.VisionGoal)))
                state = m.encode(m.WheelStateMsg(tick=k, engaged=True))
                s.put(key, state, attachment=m.pack_envelope(k, now, tag))  # tag lies
                pub.put(m.WheelCommand(tick=k, left=GOOD, right=GOOD, source="probe"), seq=k)

            def on_state(msg: Any, seq: int, stamp: int) -> None:
                with lock:
                    torques.add(round(msg.left.torque_nm / max(msg.torque_limit_nm, 1e-9), 3))

            probe.subscribe("clock", on_clock)
            probe.subscribe("wheels/state", on_state)
            probe.announce()
            deep = "[" * 100_000 + "]" * 100_000
            assert wait_until(lambda: bool(probe.get("sim/place", deep, 2.0)), 60)
            place = probe.get("sim/place", deep, 5.0)
            assert hal.wait(timeout=120) == 0, log.read_text()[-3000:]
    finally:
        if hal.poll() is None:
            hal.kill()
    answers = [json.loads(r.ok.payload.to_bytes()) for r in place if r.ok is not None]
    assert answers and "error" in answers[0], answers
    report = parse_exit_reports(log.read_text())[-1]
    drops = report["drops"]
    assert BAD not in torques and GOOD in torques, torques
    assert report["commands_applied"] >= TICKS // 2, report
    for reason in ("wrong_key", "old_stamp", "untyped", "wrong_type", "wrong_schema"):
        assert drops.get(f"wheels/command:{reason}", 0) > 0, (reason, drops)
