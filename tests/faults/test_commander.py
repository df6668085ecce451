"""The commanding peer dies, freezes or restarts: the wheels stop by the hal's command
timeout, and the run goes on. Real peers as processes; measured from the MCAP log."""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.faults.stack import FaultStack, is_stopped, read_log, stop_latency

#: the issue's bound: wheels at zero torque within this long of the last command
STOP_WALL_MS = 200.0
FAULT_TICK = 60


def _wait(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise TimeoutError(what)
        time.sleep(0.005)


def _zero_after(st: FaultStack, tick: int) -> Callable[[], bool]:
    return lambda: any(
        s.msg.tick > tick and is_stopped(s.msg) for s in st.probe.snapshot("wheels/state")
    )


def _command_after(st: FaultStack, t_ns: int) -> Callable[[], bool]:
    return lambda: any(c.msg.stamp_ns > t_ns for c in st.probe.snapshot("wheels/command"))


@pytest.mark.slow
def test_killed_explorer_stops_the_wheels_and_a_new_one_rejoins(tmp_path: Path, figure) -> None:
    ticks = 240
    st = FaultStack(tmp_path, ticks).start()
    try:
        st.wait_tick(FAULT_TICK)
        kill_ns = st.signal("explorer", signal.SIGKILL)
        kill_tick = st.probe.last_tick
        _wait(_zero_after(st, kill_tick), 3.0, "wheels did not stop after the explorer was killed")
        time.sleep(0.5)  # a stretch with no controller at all
        respawn_ns = time.time_ns()
        st.respawn("explorer")
        _wait(_command_after(st, respawn_ns), 30.0, "the new explorer never commanded")
        codes = st.finish()
    finally:
        st.kill_all()
    assert codes == {
        "hal": 0,
        "explorer": 0,
        "vision": 0,
        "recorder": 0,
        "explorer (replaced)": -signal.SIGKILL,
    }, codes

    log = read_log(st.record)
    cmds = [m for _, _, m in log["wheels/command"]]
    states = [m for _, _, m in log["wheels/state"]]
    lat = stop_latency(cmds, states, kill_ns, st.period_s, quiet_ns=respawn_ns)
    # Lockstep: the state of tick k shows the torque applied for tick k-1, so the first
    # tick without a command (last + 1) is zeroed when its wait times out and the state
    # of last + 2 shows it: two periods of simulated time, always.
    assert lat.zero_state_tick == lat.last_command_tick + 2, lat
    assert lat.wall_ms < STOP_WALL_MS, lat
    first_new = min(int(c.tick) for c in cmds if c.stamp_ns > respawn_ns)
    # No torque from the first zero state until the new explorer's first command.
    idle = [s for s in states if lat.zero_state_tick <= s.tick <= first_new]
    assert idle and all(is_stopped(s) for s in idle)

    # The run went on: every tick was logged, the new explorer answered every tick
    # after its first, and the ticks without a command are exactly the gap.
    assert [s.tick for s in states] == list(range(ticks))
    commanded = {int(c.tick) for c in cmds}
    gap = set(range(lat.last_command_tick + 1, first_new))
    assert commanded == set(range(ticks)) - gap
    hal = st.report("hal")
    # (+2: a command later than the lockstep wait, a hiccup of a loaded machine)
    assert hal["ticks"] == ticks and len(gap) <= hal["ticks_without_command"] <= len(gap) + 2, hal
    assert st.report("explorer")["commands"] == ticks - first_new
    figure(f"SIGKILL explorer at tick {kill_tick}: {lat.row()}")
    figure(
        f"restart: new explorer's first command at tick {first_new} "
        f"({(min(c.stamp_ns for c in cmds if c.stamp_ns > respawn_ns) - respawn_ns) / 1e9:.2f} s "
        f"after spawn); {len(gap)} ticks without a command; all {ticks} ticks ran"
    )


@pytest.mark.slow
def test_frozen_explorer_stops_the_wheels_by_the_command_timeout(tmp_path: Path, figure) -> None:
    ticks = 200
    freeze_s = 1.0
    st = FaultStack(tmp_path, ticks).start()
    try:
        st.wait_tick(FAULT_TICK)
        stop_ns = st.signal("explorer", signal.SIGSTOP)
        stop_tick = st.probe.last_tick
        _wait(_zero_after(st, stop_tick), 3.0, "wheels did not stop after the explorer froze")
        # Zenoh still sees the frozen peer (its lease is 10 s): the stop came from the
        # command timeout, not from the session going away.
        alive_during = st.probe.node.alive_peers(timeout_s=0.5)
        time.sleep(max(0.0, freeze_s - (time.time_ns() - stop_ns) / 1e9))
        cont_ns = st.signal("explorer", signal.SIGCONT)
        cont_tick = st.probe.last_tick
        codes = st.finish()
    finally:
        st.kill_all()
    assert codes == {"hal": 0, "explorer": 0, "vision": 0, "recorder": 0}, codes
    assert "explorer" in alive_during, alive_during

    log = read_log(st.record)
    cmds = [m for _, _, m in log["wheels/command"]]
    states = [m for _, _, m in log["wheels/state"]]
    lat = stop_latency(cmds, states, stop_ns, st.period_s, quiet_ns=cont_ns)
    assert lat.zero_state_tick == lat.last_command_tick + 2, lat
    assert lat.wall_ms < STOP_WALL_MS, lat
    assert (cont_ns - stop_ns) / 1e9 >= freeze_s * 0.9

    # Resumed: it answers the current tick again, and every tick after that.
    resumed = sorted(int(c.tick) for c in cmds if c.stamp_ns > cont_ns and c.tick >= cont_tick)
    assert resumed, "no command after SIGCONT"
    first = resumed[0]
    assert resumed == list(range(first, ticks)), resumed[:10]
    frozen_ticks = set(range(lat.last_command_tick + 1, first))
    assert all(is_stopped(s) for s in states if lat.zero_state_tick <= s.tick <= first)
    hal = st.report("hal")
    # Each tick without a command waited out the lockstep timeout; what the explorer
    # answered late (its backlog of vision messages) was dropped as stale.
    # (one may be stamped just before the SIGSTOP took hold and sent after SIGCONT)
    late = [int(c.tick) for c in cmds if lat.last_command_tick < c.tick < first]
    assert len(frozen_ticks) <= hal["ticks_without_command"] <= len(frozen_ticks) + 2, hal
    assert len(late) <= hal["drops"].get("wheels/command:stale", 0) <= len(late) + 2, hal
    figure(
        f"SIGSTOP explorer at tick {stop_tick} for {(cont_ns - stop_ns) / 1e9:.2f} s: "
        f"{lat.row()}; explorer still alive to Zenoh during the freeze"
    )
    figure(
        f"SIGCONT at tick {cont_tick}: commands again from tick {first}; "
        f"{len(frozen_ticks)} ticks without a command; {len(late)} late answers dropped as stale"
    )
