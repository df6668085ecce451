"""Hostile camera frames must not make the vision peer lose the hal's real ticks.

The vision peer pairs the two cameras' frames of a tick by sequence number. A frame
with a far-future sequence number used to prune every pending frame "older" than it,
so one hostile frame between a tick's wide and omni image lost that tick (no
vision/goal, no command: the wheels stop). Here a real vision process gets the
frames of 40 ticks from the test, with hostile frames (far future, far past, a
flood of distinct ticks) between the two halves of every tick, then a burst that
makes an old tick the newest paired one (which, without the wait limit, locked the
real ticks out for good: the fuzz test found that), then 10 clean ticks.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from controller import messages
from controller.bus import Node, parse_exit_reports
from controller.config import load_config
from controller.run import mesh, spawn_peer, stop_peer

TICKS = 40


def test_hostile_sequence_numbers_do_not_lose_real_ticks(
    tmp_path: Path, figure, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Zenoh's flood cap (controller/bus.py flood_caps) would thin out the puts this
    # test makes back to back from one link; it tests the checks behind it.
    monkeypatch.setenv("STRATA_FLOOD_CAP_HZ", "0")
    cfg = load_config(seed=0)
    buses = mesh(["vision", "cam"])
    run_config = tmp_path / "run-config.json"
    run_config.write_text(json.dumps(cfg.to_dict()))
    vision = spawn_peer("vision", run_config, buses["vision"], tmp_path / "vision.log")
    got: list[int] = []
    lock = threading.Lock()
    rng = np.random.default_rng(1)
    try:
        with Node("cam", cfg.robot.id, buses["cam"]) as cam:
            cam.subscribe(
                "vision/goal",
                lambda m, s, t: (lock.acquire(), got.append(int(m.tick)), lock.release()),
            )
            cam.announce()
            assert not cam.wait_for_peers(["vision"], 30.0), vision.tail()
            pubs = {c: cam.publisher(f"camera/{c}/image") for c in messages.CAMERAS}
            deadline = time.monotonic() + 10
            while not all(p.matched for p in pubs.values()) and time.monotonic() < deadline:
                time.sleep(0.01)
            img = rng.integers(0, 256, size=(48, 64, 3), dtype=np.uint8)
            base = 1000

            def frame(c: str, seq: int) -> None:
                pubs[c].put(messages.image_message(img, time.time_ns(), c), seq=seq)

            # one clean tick first: as in a running stack, vision has paired a tick
            # (before any, it gives up the oldest arrivals, having nothing to go by)
            frame("wide", base - 1)
            frame("omni", base - 1)
            deadline = time.monotonic() + 10
            while base - 1 not in got and time.monotonic() < deadline:
                time.sleep(0.01)
            assert base - 1 in got, "the clean tick was not paired"
            hostile = 0
            for k in range(base, base + TICKS):
                frame("wide", k)
                # between the halves of tick k: far future, far past, a flood of ticks
                frame("omni", 2**63 + k)
                frame("wide", k - 500)
                for j in range(40):
                    frame("wide", 10**12 + 1000 * k + j)
                hostile += 42
                frame("omni", k)
                time.sleep(0.005)
            # A hostile pair for an old tick makes it "the newest paired", and a burst
            # of frames near it fills the pending ticks: while that lasts the hal's
            # ticks look like the outliers. It must heal once the burst has aged out.
            old = base - 500
            frame("wide", old)
            frame("omni", old)
            for j in range(1, 41):
                frame("wide", old + j)
            hostile += 42
            time.sleep(1.3)
            heal = range(base + TICKS, base + TICKS + 10)
            for k in heal:
                frame("wide", k)
                frame("omni", k)
                time.sleep(0.005)
            want = set(range(base, base + TICKS)) | set(heal)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                with lock:
                    if want <= set(got):
                        break
                time.sleep(0.02)
            time.sleep(0.2)
    finally:
        code = stop_peer(vision)
    assert code == 0, vision.tail()
    real = sorted(t for t in got if base <= t < base + TICKS)
    assert real == list(range(base, base + TICKS)), (
        f"lost ticks {sorted(set(range(base, base + TICKS)) - set(real))}"
    )
    healed = sorted(t for t in got if t in heal)
    assert healed == list(heal), f"after the burst, lost ticks {sorted(set(heal) - set(healed))}"
    report = parse_exit_reports(vision.log_path.read_text())[-1]
    pending_cap = report["pending_max"]
    assert pending_cap <= 64, report  # bounded, however many distinct ticks arrive
    figure(
        f"{TICKS} real ticks with {hostile} hostile frames between their halves: all "
        f"{len(real)} paired and published, and all {len(heal)} after a burst that took over "
        f"the newest paired tick; pending ticks never above {pending_cap}; "
        f"drops {report['drops']}"
    )


@pytest.mark.parametrize("hostile_tick", [10**19, 2**64 - 1])
def test_explorer_policy_is_not_pinned_by_a_far_future_tick(hostile_tick: int) -> None:
    """A vision/goal with a far-future tick used to set the explorer's hold to end
    then, so every real tick after it got the same torques for ever."""
    from controller.learning.agents import RandomHold

    period = 1 / 30
    p = RandomHold(seed=3, period_s=period, hold_min_s=0.3, hold_max_s=3.0)
    p.act(0)
    p.act(hostile_tick)
    actions = {p.act(k) for k in range(1, 1 + round(3.0 / period) + 2)}
    assert len(actions) >= 2, actions  # it draws again within one longest hold
