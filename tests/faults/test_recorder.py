"""The recorder is SIGKILLed mid-run: the others run on, the dead file recovers to
its last complete chunk with ``strata log recover``, a restarted recorder writes a
new, finished file."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

from controller.mcaplog.info import describe
from tests.faults.stack import FaultStack, read_log, strata_cli

FAULT_TICK = 120  # the writer has handed at least one chunk to the OS by then


@pytest.mark.slow
def test_killed_recorder_the_run_goes_on_and_the_log_recovers(tmp_path: Path, figure) -> None:
    # Without a recorder to wait for nothing slows the lockstep (~100 ticks/s here), so
    # the run is long enough for a new recorder to start up and hear a good part of it.
    ticks = 900
    st = FaultStack(tmp_path, ticks).start()
    second = tmp_path / "run-2.mcap"
    try:
        st.wait_tick(FAULT_TICK)
        st.signal("recorder", signal.SIGKILL)
        kill_tick = st.probe.last_tick
        time.sleep(0.3)
        after_kill = st.probe.last_tick
        st.respawn("recorder", ["--out", str(second)])
        codes = st.finish()
    finally:
        st.kill_all()
    assert codes == {
        "hal": 0,
        "explorer": 0,
        "vision": 0,
        "recorder": 0,
        "recorder (replaced)": -signal.SIGKILL,
    }, codes
    assert after_kill > kill_tick, "no tick after the recorder died"

    # The others ran on: every tick reached the probe, every tick was commanded.
    clock = sorted(int(s.msg.tick) for s in st.probe.snapshot("clock"))
    assert clock == list(range(ticks))
    hal = st.report("hal")
    # (a command later than the 150 ms lockstep wait is a scheduling hiccup of this
    # shared 2-core machine, not the fault, seen anywhere in a run: allow 2 %)
    assert hal["ticks"] == ticks and hal["ticks_without_command"] <= ticks // 50, hal

    # The dead file has no summary; recover keeps every complete chunk.
    info = strata_cli("log", "info", str(st.record))
    assert info.returncode == 1 and "without a footer" in info.stderr, (info.stdout, info.stderr)
    recovered = tmp_path / "recovered.mcap"
    out = strata_cli("log", "recover", str(st.record), "-o", str(recovered))
    assert out.returncode == 0, out.stderr
    assert describe(recovered).finished
    rec = read_log(recovered)
    rticks = [m.tick for _, _, m in rec["clock"]]
    assert rticks == list(range(len(rticks))), "recovered ticks are not 0..K in order"
    # The writer hands a chunk to the OS at least every flush interval (1 s) or
    # chunk_size; a SIGKILL loses at most the chunk being filled.
    assert 0 < len(rticks) <= kill_tick + 1
    lost = kill_tick + 1 - len(rticks)
    # Every message of the recovered ticks is there (chunks are whole).
    for topic in ("camera/wide/image", "camera/omni/image", "wheels/state", "vision/goal"):
        got = [m.tick if hasattr(m, "tick") else seq for seq, _, m in rec[topic]]
        assert set(range(len(rticks) - 1)) <= set(got), topic

    # The new recorder wrote a finished file from where it joined to the last tick.
    assert describe(second).finished
    new = read_log(second)
    nticks = [m.tick for _, _, m in new["clock"]]
    assert nticks == list(range(nticks[0], ticks)), (nticks[:3], nticks[-3:])
    assert st.report("recorder")["heard"].get("no_envelope", 0) == 0
    assert st.report("recorder")["clock_refused"] == {}  # a real run: every clock believed
    figure(
        f"SIGKILL recorder at tick {kill_tick}: {after_kill - kill_tick} ticks in the next 0.3 s, "
        f"all {ticks} ticks ran, {hal['ticks_without_command']} without a command; "
        f"recover kept ticks 0..{len(rticks) - 1} "
        f"({lost} ticks lost with the unfinished chunk): {out.stdout.strip().splitlines()[0].split(' into ')[0]}"
    )
    figure(
        f"restarted recorder: a finished file with ticks {nticks[0]}..{ticks - 1} "
        f"(joined {nticks[0] - kill_tick} ticks after the kill)"
    )
