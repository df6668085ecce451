"""The learner peer when its vision dies: no state, so it stops commanding motion
and says so."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from tests.faults.stack import FaultStack, read_log

pytestmark = pytest.mark.slow


def test_vision_dies_the_learner_commands_zero_and_says_why(tmp_path: Path) -> None:
    st = FaultStack(
        tmp_path,
        ticks=100,
        seed=3,
        controller="learner",
        controller_args=[
            "--mode",
            "explore",
            "--level",
            "0",
            "--hierarchy",
            str(tmp_path / "h.npz"),
            "--vision-timeout",
            "0.5",
        ],
    ).start()
    try:
        st.wait_tick(60)
        t_kill = st.signal("vision", signal.SIGKILL)
        deadline_tick = st.probe.last_tick + 12  # > 0.5 s of the hal's 150 ms waits
        st.wait_tick(deadline_tick, timeout_s=30)
        cmds = [s.msg for s in st.probe.snapshot("wheels/command")]
    finally:
        codes = st.finish()
    after = [c for c in cmds if c.stamp_ns > t_kill]
    blind = [c for c in after if c.source == "learner:no-vision"]
    assert blind, [c.source for c in after]
    assert all(c.left == 0.0 and c.right == 0.0 for c in blind)
    moving = [c for c in after if c.source != "learner:no-vision" and (c.left or c.right)]
    # at most the command of the tick already in flight when vision died
    assert len(moving) <= 1, moving
    first_blind_s = (min(c.stamp_ns for c in blind) - t_kill) / 1e9
    text = st.peers["learner"].log_path.read_text()
    assert "no vision" in text
    # the wheels: zero torque from the first tick without vision on. The state of tick
    # k shows the torque applied for tick k-1; the one command allowed in flight (for
    # the tick after the last one stamped before the kill) shows one tick later.
    log = read_log(st.record, ("wheels/state",))
    last_vision_tick = max(c.tick for c in cmds if c.stamp_ns < t_kill)
    last_motion_tick = max((c.tick for c in cmds if c.left or c.right), default=0)
    assert last_motion_tick <= last_vision_tick + 1, (last_motion_tick, last_vision_tick)
    states = [m for _, _, m in log["wheels/state"] if m.tick > last_motion_tick + 1]
    assert states and all(s.left.torque_nm == 0.0 and s.right.torque_nm == 0.0 for s in states)
    assert codes["learner"] == 0 and codes["hal"] == 0
    print(
        f"\nvision SIGKILLed at tick ~60: the learner commanded zero ('learner:no-vision') "
        f"{first_blind_s * 1e3:.0f} ms later ({len(blind)} such commands) and logged why; "
        f"{len(states)} wheel states after it, all zero torque"
    )
