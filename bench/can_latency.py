"""Command -> CAN frame latency and the highest sustained command rate of the CAN drive.

On python-can's virtual bus with the emulated ODrive: ``drive.apply()`` is called with a
torque that encodes the command's number; another bus on the same channel timestamps
each Set_Input_Torque frame of the left wheel as it arrives. Latency = arrival - call.

A rate is *sustained* when at least 99 % of the commands reach the bus (the tx loop
coalesces setpoints it cannot send in time, so the last one always wins) and the p99
latency stays under 5 ms.

    python bench/can_latency.py [--seconds 1.0]
"""

from __future__ import annotations

import argparse
import logging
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
                k = round((struct.unpack("<f", m.data)[0] - 0.01) / STEP)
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0)
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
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
