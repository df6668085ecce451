"""Fault injection figures, repeated: how fast the wheels stop when the commanding
peer dies or freezes, how fast a new one takes over, what a frozen recorder does.

Real peers as processes on loopback (the harness of ``tests/faults``), the test
process as the probe that times everything from the messages' own stamps.

1. ``--cycles`` times in one run: SIGKILL the explorer, wait for zero torque, start a
   new one, wait for its commands. Per cycle: wall ms from the last command to the
   first zero-torque wheel state, sim ms, ticks without a command, restart time.
2. The same with SIGSTOP / SIGCONT.
3. The recorder frozen (SIGSTOP) for ``--freeze`` s: the longest stall of the clock
   (the hal's puts block on the frozen peer's full queue until Zenoh gives the link
   up, ``wait_before_close``, 5 s by default) and whether the ticks go on.

    python bench/faults.py [--cycles 5] [--freeze 8] [--skip-recorder]

Prints a table; the last line is
``kill_stop_ms_max=.. kill_recovery_s_median=.. sigstop_stop_ms_max=.. ...
recorder_freeze_stall_s=..``.
"""

from __future__ import annotations

import argparse
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.faults.stack import FaultStack, is_stopped, stop_latency  # noqa: E402


def _wait(pred, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise TimeoutError(what)
        time.sleep(0.005)


def _zero_after(st: FaultStack, tick: int):
    return lambda: any(
        s.msg.tick > tick and is_stopped(s.msg) for s in st.probe.snapshot("wheels/state")
    )


def _command_after(st: FaultStack, t_ns: int):
    return lambda: any(c.msg.stamp_ns > t_ns for c in st.probe.snapshot("wheels/command"))


def commander_cycles(tmp: Path, sig: signal.Signals, cycles: int) -> list[dict[str, float]]:
    st = FaultStack(tmp, 100_000, record=False).start()
    rows = []
    try:
        st.wait_tick(60)
        for _ in range(cycles):
            fault_ns = st.signal("explorer", sig)
            tick = st.probe.last_tick
            _wait(_zero_after(st, tick), 5.0, "no zero torque")
            time.sleep(0.3)
            t_ns = time.time_ns()
            if sig == signal.SIGKILL:
                st.respawn("explorer")
            else:
                st.signal("explorer", signal.SIGCONT)
            _wait(_command_after(st, t_ns), 30.0, "no command after recovery")
            time.sleep(0.5)
            seen = st.probe.snapshot("wheels/command")
            cmds = [c.msg for c in seen]
            states = [s.msg for s in st.probe.snapshot("wheels/state")]
            lat = stop_latency(cmds, states, fault_ns, st.period_s)
            # The first command that counted: it answers tick k and arrived before the
            # clock of k + 1 (a frozen explorer's late answers for past ticks do not).
            clock = {int(c.msg.tick): c.arrived_ns for c in st.probe.snapshot("clock")}
            ok = [
                c
                for c in seen
                if c.msg.stamp_ns > t_ns
                and c.msg.tick > lat.last_command_tick
                and c.arrived_ns < clock.get(int(c.msg.tick) + 1, 2**63)
            ]
            eff = min(ok, key=lambda c: c.msg.tick)
            first, first_ns = int(eff.msg.tick), eff.msg.stamp_ns
            rows.append(
                {
                    "wall_ms": lat.wall_ms,
                    "after_signal_ms": lat.after_fault_ms,
                    "sim_ms": lat.sim_ms,
                    "ticks_without_command": first - lat.last_command_tick - 1,
                    "recovery_s": (first_ns - t_ns) / 1e9,
                }
            )
        st.peers["hal"].proc.send_signal(signal.SIGINT)
        st.finish()
    finally:
        st.kill_all()
    return rows


def recorder_freeze(tmp: Path, freeze_s: float) -> dict[str, float]:
    st = FaultStack(tmp, 100_000).start()
    try:
        st.wait_tick(60)
        stop_ns = st.signal("recorder", signal.SIGSTOP)
        time.sleep(freeze_s)
        cont_ns = st.signal("recorder", signal.SIGCONT)
        time.sleep(1.0)
        st.peers["hal"].proc.send_signal(signal.SIGINT)
        st.finish()
    finally:
        st.kill_all()
    clock = sorted(st.probe.snapshot("clock"), key=lambda s: s.msg.tick)
    during = [c for c in clock if stop_ns <= c.arrived_ns <= cont_ns]
    gaps = [(b.arrived_ns - a.arrived_ns) / 1e9 for a, b in zip(during, during[1:], strict=False)]
    if not gaps:
        return {"stall_s": float("nan"), "ticks_during_freeze": len(during), "ticks_after_stall": 0}
    i = max(range(len(gaps)), key=gaps.__getitem__)
    return {
        "stall_s": gaps[i],
        "stall_start_s": (during[i].arrived_ns - stop_ns) / 1e9,
        "ticks_during_freeze": len(during),
        "ticks_after_stall": len(during) - (i + 1),
    }  # still frozen, ticking again


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=5)
    ap.add_argument("--freeze", type=float, default=8.0, help="recorder freeze, s")
    ap.add_argument("--skip-recorder", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="strata-faults-"))
    summary: dict[str, float] = {}
    for name, sig in (
        ("SIGKILL explorer + restart", signal.SIGKILL),
        ("SIGSTOP/SIGCONT explorer", signal.SIGSTOP),
    ):
        d = tmp / sig.name
        d.mkdir()
        rows = commander_cycles(d, sig, args.cycles)
        print(f"{name}: {len(rows)} cycles")
        print(
            f"  {'wall ms':>8} {'after signal':>12} {'sim ms':>7} {'ticks w/o cmd':>13} {'recovery s':>10}"
        )
        for r in rows:
            print(
                f"  {r['wall_ms']:8.0f} {r['after_signal_ms']:12.0f} {r['sim_ms']:7.1f} "
                f"{r['ticks_without_command']:13d} {r['recovery_s']:10.2f}"
            )
        walls = [r["wall_ms"] for r in rows]
        print(
            f"  stop: wall ms min {min(walls):.0f} median {statistics.median(walls):.0f} "
            f"max {max(walls):.0f} (bound 200); recovery median "
            f"{statistics.median(r['recovery_s'] for r in rows):.2f} s"
        )
        key = "kill" if sig == signal.SIGKILL else "sigstop"
        summary[f"{key}_stop_ms_max"] = max(walls)
        summary[f"{key}_recovery_s_median"] = statistics.median(r["recovery_s"] for r in rows)
    if not args.skip_recorder:
        d = tmp / "recorder"
        d.mkdir()
        r = recorder_freeze(d, args.freeze)
        print(
            f"recorder SIGSTOP for {args.freeze:g} s: the clock stalled {r['stall_s']:.1f} s "
            f"from {r.get('stall_start_s', float('nan')):.1f} s into the freeze; "
            f"{r['ticks_during_freeze']} ticks during the freeze, {r['ticks_after_stall']} of "
            f"them after the stall while the recorder was still frozen"
        )
        summary["recorder_freeze_stall_s"] = r["stall_s"]
    print(" ".join(f"{k}={v:.3g}" for k, v in summary.items()))
    print(f"(peer logs in {tmp})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
