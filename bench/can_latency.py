"""Command -> CAN frame latency, the highest sustained command rate, and the stop latency
of the CAN drive.

On python-can's virtual bus with the emulated ODrive: ``drive.apply()`` is called with a
torque that encodes the command's number; another bus on the same channel timestamps
each Set_Input_Torque frame of the left wheel as it arrives. Latency = arrival - call.

A rate is *sustained* when at least 99 % of the commands reach the bus (the tx loop
coalesces setpoints it cannot send in time, so the last one always wins) and the p99
latency stays under 5 ms.

Stop latency: with the shipped defaults (``command_timeout_s`` 0.2, setpoint period
10 ms) a torque is commanded, then no more commands; the time from that last
``apply()`` to the first zero Set_Input_Torque frame is taken from the frames' bus
timestamps (python-can's virtual bus stamps each frame as it is sent), over
``--trials`` trials, on a quiet bus and under a flood of foreign frames. The
distribution is printed; every trial must be under 200 ms.

    python bench/can_latency.py [--seconds 1.0] [--trials 50] [--stop-only]
"""

from __future__ import annotations

import argparse
import logging
import math
import statistics
import struct
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import can  # noqa: E402

from hal.can.drive import CanDriveConfig, CanWheelDrive  # noqa: E402
from hal.can.emulator import EmulatedODrive  # noqa: E402
from hal.drive import DriveConfig  # noqa: E402

STEP = 1e-4  # torque quantum that numbers the commands (exact in float32 after rounding)
N_CODES = 4000


def _code(k: int) -> float:
    return 0.01 + (k % N_CODES) * STEP


def run(rate_hz: float, seconds: float, channel: str) -> dict[str, float]:
    arrivals: dict[int, float] = {}
    stop = threading.Event()
    sniff = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)

    def listen() -> None:
        while not stop.is_set():
            m = sniff.recv(timeout=0.02)
            if m is not None and m.arbitration_id == 0x00E:
                t = time.monotonic()
                k = round((struct.unpack_from("<f", m.data)[0] - 0.01) / STEP)
                arrivals.setdefault(k, t)

    th = threading.Thread(target=listen, daemon=True)
    th.start()
    cc = CanDriveConfig(interface="virtual", channel=channel, setpoint_period_s=0.01)
    sent: dict[int, float] = {}
    with (
        EmulatedODrive(channel, (0, 1)),
        CanWheelDrive(cc, DriveConfig(command_timeout_s=1.0)) as d,
    ):
        n = min(int(rate_hz * seconds), N_CODES)
        period = 1.0 / rate_hz
        t_next = time.monotonic()
        t0 = t_next
        for k in range(n):
            # sleep, never spin: a spinning thread holds the GIL for the whole switch
            # interval (5 ms) and the latency measured would be the GIL's
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            sent[k] = time.monotonic()
            d.apply(_code(k), 0.0)
            t_next += period
        elapsed = time.monotonic() - t0
        time.sleep(0.05)
    stop.set()
    th.join(1.0)
    sniff.shutdown()
    lat = sorted(arrivals[k] - sent[k] for k in sent if k in arrivals)
    q = statistics.quantiles(lat, n=100) if len(lat) > 2 else [float("nan")] * 99
    return {
        "rate_hz": n / elapsed,
        "delivered": len(lat) / max(1, n),
        "p50_ms": q[49] * 1e3,
        "p99_ms": q[98] * 1e3,
    }


def stop_latency(trials: int, channel: str, flood: bool) -> list[float]:
    """Seconds from the last ``apply()`` to the first zero-torque frame, per trial,
    from bus timestamps, with the shipped drive defaults."""
    zero = bytes(8)
    out: list[float] = []
    stop = threading.Event()
    sniff = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    flooder = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)

    def flood_bus() -> None:
        # foreign traffic (node 0x3E), ~2000 frames/s: about half of what a 500 kbit/s
        # bus carries at most (8-byte frames), all of it read by the drive's rx thread
        msg = can.Message(arbitration_id=0x3E << 5 | 0x09, data=bytes(8), is_extended_id=False)
        while not stop.is_set():
            for _ in range(4):
                flooder.send(msg)
            time.sleep(0.002)

    th = threading.Thread(target=flood_bus, daemon=True)
    cc = CanDriveConfig(interface="virtual", channel=channel)
    with EmulatedODrive(channel, (0, 1)), CanWheelDrive(cc, DriveConfig()) as d:
        if flood:
            th.start()
        for _ in range(trials):
            if d.health.value == "fault":  # an overloaded machine starves the emulator
                print(f"  (drive fault, re-armed; that trial not counted: {d.fault_reason})")
                d.rearm()
                time.sleep(0.1)  # let the re-arm's zero frames pass before the next trial
            while sniff.recv(0) is not None:  # what came before this trial
                pass
            faults = d.stats["faults"]
            t_cmd = time.time()  # the bus stamps frames with time.time() as they are sent
            d.apply(0.3, 0.3)
            t_zero = None
            while time.time() - t_cmd < 1.0:
                m = sniff.recv(0.05)
                if (
                    m is not None
                    and m.arbitration_id == 0x00E
                    and bytes(m.data) == zero
                    and m.timestamp > t_cmd
                ):
                    t_zero = m.timestamp
                    break
            if d.stats["faults"] == faults:  # a fault's own stop is not the timeout's
                out.append(math.inf if t_zero is None else t_zero - t_cmd)
            time.sleep(0.05)  # the timeout idles the axes; the next apply re-engages
    stop.set()
    if flood:
        th.join(1.0)
    sniff.shutdown()
    flooder.shutdown()
    return out


def _print_stop(label: str, lat: list[float]) -> bool:
    ms = sorted(x * 1e3 for x in lat)
    q = statistics.quantiles(ms, n=100) if len(ms) > 2 else [float("nan")] * 99
    over = sum(1 for x in ms if x >= 200.0)
    print(
        f"{label:>12}: n {len(ms)}  min {ms[0]:.1f}  p50 {q[49]:.1f}  p90 {q[89]:.1f}  "
        f"p99 {q[98]:.1f}  max {ms[-1]:.1f} ms   >= 200 ms: {over}"
    )
    edges = list(range(170, 215, 5))
    hist = [sum(1 for x in ms if lo <= x < lo + 5) for lo in edges]
    print(
        "              "
        + "  ".join(f"{lo}-{lo + 5}:{n}" for lo, n in zip(edges, hist, strict=True))
    )
    return over == 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--trials", type=int, default=50, help="stop-latency trials per bus")
    ap.add_argument("--stop-only", action="store_true", help="only the stop latency")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    print("stop latency, last command -> first zero-torque frame (shipped defaults):")
    ok = _print_stop("quiet bus", stop_latency(args.trials, "bench-stop", flood=False))
    ok &= _print_stop("bus flood", stop_latency(args.trials, "bench-stop-flood", flood=True))
    print(f"zero torque within 200 ms in every trial: {'yes' if ok else 'NO'}")
    if args.stop_only:
        return
    best = 0.0
    print(f"{'target Hz':>10} {'achieved':>9} {'delivered':>9} {'p50 ms':>7} {'p99 ms':>7}")
    for i, rate in enumerate([100, 300, 500, 1000, 2000, 4000]):
        r = run(rate, args.seconds, f"bench-{i}")
        ok = r["delivered"] >= 0.99 and r["p99_ms"] < 5.0
        if ok:
            best = max(best, r["rate_hz"])
        print(
            f"{rate:>10} {r['rate_hz']:>9.0f} {100 * r['delivered']:>8.1f}% "
            f"{r['p50_ms']:>7.3f} {r['p99_ms']:>7.3f} {'sustained' if ok else ''}"
        )
    print(f"highest sustained command rate: {best:.0f} Hz (>= 99 % delivered, p99 < 5 ms)")


if __name__ == "__main__":
    main()
