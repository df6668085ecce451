"""Lockstep tick rate with and without a flood from one peer, in the same run.

The real stack (hal with the PyBullet world, vision, explorer; ``strata node``
processes on loopback, the default bus) runs; the tick rate is measured from the
clock messages in windows of ``--window`` s each:

1. no flood;
2. a spinner: one process spinning a core and doing nothing with Zenoh, so what a
   flood costs only by taking a core (the flooder's own CPU) is known;
3. one peer putting stale wheel commands (tick 0, fresh stamp) on the hal as fast as
   it can (its put rate is printed: about 100 k puts/s on an idle machine);
4. one peer putting current-tick vision goals on the explorer (each goal the tick the
   hal just announced), as fast as it can;
5. no flood again (the machine's own drift over the run).

The baseline is the mean of the two no-flood windows. The flooders number their puts
(Zenoh source info), as a Strata publisher does, so the peers count what Zenoh's
per-link cap dropped (``missed``); ``--anonymous`` floods without numbers.

    python bench/flood.py [--window 8]
    STRATA_FLOOD_CAP_HZ=0 python bench/flood.py   # without Zenoh's per-link cap

Prints one figure per line, the machine's load first (the figures are this machine's
under that load); the last line is ``ticks_per_s=A spinner=S stale_flood=B
goal_flood=C`` with each one's cost in % of A.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controller.bus import BusOptions, flood_cap_hz  # noqa: E402
from tests.faults.stack import FaultStack, Probe  # noqa: E402

FLOODER = r"""
import json, os, signal, sys, threading, time
import zenoh
from controller import messages as m
from controller.bus import BusOptions, zenoh_config
mode, connect, want, numbered = sys.argv[1], json.loads(sys.argv[2]), float(sys.argv[3]), sys.argv[4] == "1"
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
pid = pub.id
time.sleep(1.0)
print("flooding", flush=True)
n, t0 = 0, time.monotonic()
stale = m.encode(m.WheelCommand(tick=0, left=1.0, right=1.0, source="flood"))
while not stop.is_set():
    if mode == "goal":
        payload = m.encode(m.VisionGoal(tick=tick[0]))
        att = m.pack_envelope(tick[0], time.time_ns(), tag)
    else:
        payload, att = stale, m.pack_envelope(0, time.time_ns(), tag)
    for i in range(n, n + 100):
        if numbered:
            pub.put(payload, attachment=att, source_info=zenoh.SourceInfo(pid, i))
        else:
            pub.put(payload, attachment=att)
    n += 100
    ahead = n / want - (time.monotonic() - t0)
    if ahead > 0:
        time.sleep(ahead)
print(json.dumps({"puts": n, "s": time.monotonic() - t0}), flush=True)
s.close()
"""

#: a process that takes one core and nothing else (no Zenoh, no sockets)
SPINNER = r"""
import signal, sys
signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
while True:
    pass
"""


def rate(st: FaultStack, window_s: float) -> float:
    """Ticks per second over the next ``window_s`` seconds."""
    k0, t0 = st.probe.last_tick, time.monotonic()
    time.sleep(window_s)
    return (st.probe.last_tick - k0) / (time.monotonic() - t0)


def _reap(p: subprocess.Popen[str], started: float) -> float:
    """Wait for ``p``; the cores it used on average since ``started`` (CPU s / wall s)."""
    _, _, ru = os.wait4(p.pid, 0)
    p.returncode = 0  # reaped here: Popen must not wait for it again
    return (ru.ru_utime + ru.ru_stime) / max(time.monotonic() - started, 1e-9)


def spinner(st: FaultStack, window_s: float) -> tuple[float, float]:
    """(ticks/s, the spinner's cores) with one process spinning a core."""
    t0 = time.monotonic()
    p = subprocess.Popen([sys.executable, "-c", SPINNER], text=True)
    time.sleep(1.0)
    r = rate(st, window_s)
    p.terminate()
    return r, _reap(p, t0)


def start_flooder(
    mode: str, connect: list[str], puts_per_s: float, numbered: bool
) -> subprocess.Popen[str]:
    """The flooder process (``FLOODER``) connected to ``connect``, once it says it floods."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    p = subprocess.Popen(
        [sys.executable, "-c", FLOODER, mode, json.dumps(connect), str(puts_per_s)]
        + ["1" if numbered else "0"],
        stdout=subprocess.PIPE,
        env=env,
        text=True,
    )
    assert p.stdout is not None
    p.stdout.readline()  # "flooding" (it may take seconds to start under load)
    return p


def flood(
    st: FaultStack, mode: str, target: str, window_s: float, puts_per_s: float, numbered: bool
) -> tuple[float, float, float]:
    """(ticks/s, the flooder's puts/s, its cores) with one flooder connected to ``target``."""
    t0 = time.monotonic()
    p = start_flooder(mode, st.buses[target].listen, puts_per_s, numbered)
    assert p.stdout is not None
    time.sleep(0.5)
    r = rate(st, window_s)
    p.terminate()
    out = p.stdout.read()
    cores = _reap(p, t0)
    stats = json.loads(out.strip().splitlines()[-1])
    return r, stats["puts"] / stats["s"], cores


def cost(r: float, base: float) -> str:
    return f"{100 * (1 - r / base):.1f} % slower"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--window", type=float, default=8.0, help="seconds per measurement")
    ap.add_argument("--rate", type=float, default=100_000, help="the flooder's puts/s at most")
    ap.add_argument("--anonymous", action="store_true", help="flood without sample numbers")
    args = ap.parse_args()
    print(f"load average (1, 5, 15 min): {os.getloadavg()}, {os.cpu_count()} cores")
    cap = flood_cap_hz(BusOptions())
    print(
        f"Zenoh per-link cap (STRATA_FLOOD_CAP_HZ): {f'{cap:g} puts/s per key' if cap else 'off'}"
    )
    Probe.TOPICS = ("clock",)  # type: ignore[assignment]  # the clock only, never a flood
    tmp = Path(tempfile.mkdtemp(prefix="strata-flood-"))
    st = FaultStack(tmp, 1_000_000, record=False).start()
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    try:
        st.wait_tick(60)
        base1 = rate(st, args.window)
        print(f"no flood: {base1:.1f} ticks/s")
        spin, spin_cores = spinner(st, args.window)
        print(f"spinner (one process on {spin_cores:.2f} cores, no Zenoh): {spin:.1f} ticks/s")
        numbered = not args.anonymous
        stale, stale_puts, stale_cores = flood(st, "stale", "hal", args.window, args.rate, numbered)
        print(
            f"stale-command flood ({stale_puts:.0f} puts/s into the hal, the flooder on "
            f"{stale_cores:.2f} cores): {stale:.1f} ticks/s"
        )
        goal, goal_puts, goal_cores = flood(
            st, "goal", "explorer", args.window, args.rate, numbered
        )
        print(
            f"current-tick goal flood ({goal_puts:.0f} puts/s into the explorer, the flooder "
            f"on {goal_cores:.2f} cores): {goal:.1f} ticks/s"
        )
        base2 = rate(st, args.window)
        print(f"no flood again: {base2:.1f} ticks/s")
        for name in ("explorer", "vision", "hal"):  # SIGINT: each writes its exit report
            st.peers[name].proc.send_signal(signal.SIGINT)
            st.peers[name].proc.wait(timeout=30)
    finally:
        st.kill_all()
        st.probe.close()
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    base = (base1 + base2) / 2
    print(f"baseline (mean of the no-flood windows): {base:.1f} ticks/s")
    print(f"  spinner: {cost(spin, base)}")
    print(f"  stale-command flood: {cost(stale, base)}")
    print(f"  current-tick goal flood: {cost(goal, base)}")
    bench_cpu = cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime
    print(f"this process (the probe) used {bench_cpu:.1f} CPU s over the run")
    for name in ("hal", "explorer"):
        try:
            rep = st.report(name)
            print(f"{name} drops: {rep['drops']}")
        except AssertionError:
            print(f"{name}: no exit report")
    print(f"load average after: {os.getloadavg()}")
    print(
        f"ticks_per_s={base:.1f} spinner={spin:.1f} stale_flood={stale:.1f} "
        f"goal_flood={goal:.1f} spinner_cost={100 * (1 - spin / base):.1f}% "
        f"stale_cost={100 * (1 - stale / base):.1f}% goal_cost={100 * (1 - goal / base):.1f}%"
    )


if __name__ == "__main__":
    main()
