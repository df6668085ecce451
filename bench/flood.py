"""Lockstep tick rate with and without a flood from one peer, in the same run.

The real stack (hal with the PyBullet world, vision, explorer; ``strata node``
processes on loopback) runs; the tick rate is measured from the clock messages in
three windows of ``--window`` s each:

1. no flood;
2. one peer putting stale wheel commands (tick 0, fresh stamp) on the hal as fast as
   it can (its put rate is printed: about 100 k puts/s on an idle machine);
3. one peer putting current-tick vision goals on the explorer (each goal the tick the
   hal just announced), as fast as it can.

    python bench/flood.py [--window 8]
    STRATA_FLOOD_CAP_HZ=2000 python bench/flood.py   # with Zenoh's per-link cap

Prints one figure per line, the machine's load first (the figures are this machine's
under that load); the last line is ``ticks_per_s=A stale_flood=B goal_flood=C``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.faults.stack import FaultStack  # noqa: E402

FLOODER = r"""
import json, os, signal, sys, threading, time
import zenoh
from controller import messages as m
from controller.bus import BusOptions, zenoh_config
mode, connect, want = sys.argv[1], json.loads(sys.argv[2]), float(sys.argv[3])
s = zenoh.open(zenoh_config(BusOptions([], connect, "")))
stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *a: stop.set())
tick = [0]
if mode == "goal":
    def on_clock(sample):
        tick[0] = m.decode("clock", sample.payload.to_bytes()).tick
    s.declare_subscriber(m.key("r0", "clock"), on_clock)
    key, tag = m.key("r0", "vision/goal"), m.type_tag(m.VisionGoal)
else:
    key, tag = m.key("r0", "wheels/command"), m.type_tag(m.WheelCommand)
pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
time.sleep(1.0)
n, t0 = 0, time.monotonic()
stale = m.encode(m.WheelCommand(tick=0, left=1.0, right=1.0, source="flood"))
while not stop.is_set():
    if mode == "goal":
        payload = m.encode(m.VisionGoal(tick=tick[0]))
        att = m.pack_envelope(tick[0], time.time_ns(), tag)
    else:
        payload, att = stale, m.pack_envelope(0, time.time_ns(), tag)
    for _ in range(100):
        pub.put(payload, attachment=att)
    n += 100
    ahead = n / want - (time.monotonic() - t0)
    if ahead > 0:
        time.sleep(ahead)
print(json.dumps({"puts": n, "s": time.monotonic() - t0}), flush=True)
s.close()
"""


def rate(st: FaultStack, window_s: float) -> float:
    """Ticks per second over the next ``window_s`` seconds."""
    k0, t0 = st.probe.last_tick, time.monotonic()
    time.sleep(window_s)
    return (st.probe.last_tick - k0) / (time.monotonic() - t0)


def flood(
    st: FaultStack, mode: str, target: str, window_s: float, puts_per_s: float
) -> tuple[float, float]:
    """(ticks/s, the flooder's puts/s) with one flooder connected to ``target``."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    connect = json.dumps(st.buses[target].listen)
    p = subprocess.Popen(
        [sys.executable, "-c", FLOODER, mode, connect, str(puts_per_s)],
        stdout=subprocess.PIPE,
        env=env,
        text=True,
    )
    time.sleep(2.0)  # connected and flooding
    r = rate(st, window_s)
    p.terminate()
    out, _ = p.communicate(timeout=30)
    stats = json.loads(out.strip().splitlines()[-1])
    return r, stats["puts"] / stats["s"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--window", type=float, default=8.0, help="seconds per measurement")
    ap.add_argument("--rate", type=float, default=100_000, help="the flooder's puts/s at most")
    args = ap.parse_args()
    print(f"load average (1, 5, 15 min): {os.getloadavg()}")
    cap = os.environ.get("STRATA_FLOOD_CAP_HZ")
    print(f"Zenoh per-link cap (STRATA_FLOOD_CAP_HZ): {cap or 'off'}")
    tmp = Path(tempfile.mkdtemp(prefix="strata-flood-"))
    st = FaultStack(tmp, 1_000_000, record=False).start()
    try:
        st.wait_tick(60)
        base = rate(st, args.window)
        print(f"no flood: {base:.1f} ticks/s")
        stale, stale_puts = flood(st, "stale", "hal", args.window, args.rate)
        print(
            f"stale-command flood ({stale_puts:.0f} puts/s into the hal): {stale:.1f} ticks/s "
            f"({100 * (1 - stale / base):.1f} % slower)"
        )
        goal, goal_puts = flood(st, "goal", "explorer", args.window, args.rate)
        print(
            f"current-tick goal flood ({goal_puts:.0f} puts/s into the explorer): {goal:.1f} "
            f"ticks/s ({100 * (1 - goal / base):.1f} % slower)"
        )
        for name in ("explorer", "vision", "hal"):  # SIGINT: each writes its exit report
            st.peers[name].proc.send_signal(signal.SIGINT)
            st.peers[name].proc.wait(timeout=30)
    finally:
        st.kill_all()
        st.probe.close()
    for name in ("hal", "explorer"):
        try:
            rep = st.report(name)
            print(f"{name} drops: {rep['drops']}")
        except AssertionError:
            print(f"{name}: no exit report")
    print(f"load average after: {os.getloadavg()}")
    print(f"ticks_per_s={base:.1f} stale_flood={stale:.1f} goal_flood={goal:.1f}")


if __name__ == "__main__":
    main()
