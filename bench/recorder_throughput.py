"""Recorder throughput: LogWriter against the raw mcap writer on the same data.

Data: a lockstep tick is two RGB camera frames (128x96x3 = 36.9 kB each, a smooth
scene plus sensor noise, so zstd sees realistic content) and six small messages
(odometry, wheel torques, vision centroids...: 40-120 B). Prints:

- MB/s and msgs/s of the raw ``mcap.writer.Writer`` (zstd, 1 MiB chunks), of LogWriter
  synchronous and queued, and their ratio to raw, measured in this one run;
- paced runs at the fastest lockstep rate (150 ticks/s) and above it: messages dropped
  and the worst time a write() call took.

Run: ``python bench/recorder_throughput.py [--ticks N] [--repeat R] [--seconds S]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

# Run from a source tree (``python bench/recorder_throughput.py``) without installing.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from controller.mcaplog.writer import LogWriter  # noqa: E402

SMALL_SIZES = (48, 64, 96, 120, 40, 80)


def make_ticks(n: int, seed: int = 0) -> list[list[tuple[int, bytes]]]:
    """n ticks, each [(channel index, payload)]; channels 0,1 images, 2..7 small."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:96, 0:128]
    ticks = []
    for i in range(n):
        tick = []
        for cam in range(2):
            base = np.stack([xx * 2 + i, yy * 2 + cam * 40, (xx + yy + i) % 256], -1) % 256
            img = np.clip(base + rng.normal(0, 6, base.shape), 0, 255).astype(np.uint8)
            tick.append((cam, img.tobytes()))
        for k, size in enumerate(SMALL_SIZES):
            tick.append((2 + k, rng.integers(0, 256, size, dtype=np.uint8).tobytes()))
        ticks.append(tick)
    return ticks


def bench_raw(ticks: list, path: Path) -> float:
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
        w.start()
        ids = []
        for k in range(8):
            s = w.register_schema(f"S{k}", "protobuf", b"schema")
            ids.append(w.register_channel(f"strata/ch{k}", "protobuf", s))
        for i, tick in enumerate(ticks):
            t = i * 6_666_667
            for seq, (k, data) in enumerate(tick):
                w.add_message(ids[k], t, data, t, seq)
        w.finish()
    return time.perf_counter() - t0


def bench_logwriter(ticks: list, path: Path, queue_size: int) -> tuple[float, float]:
    """(total seconds to closed file, seconds spent inside write() calls)."""
    t0 = time.perf_counter()
    in_write = 0.0
    with LogWriter(path, queue_size=queue_size) as w:
        ids = [
            w.add_channel(f"strata/ch{k}", f"S{k}", "protobuf", b"schema", "protobuf")
            for k in range(8)
        ]
        for i, tick in enumerate(ticks):
            t = i * 6_666_667
            a = time.perf_counter()
            for seq, (k, data) in enumerate(tick):
                w.write(ids[k], data, t, t, seq)
            in_write += time.perf_counter() - a
        st = w.close()
    # The throughput runs size the queue to hold the whole burst: nothing may be lost.
    assert st.messages_dropped == 0, st
    return time.perf_counter() - t0, in_write


def paced(ticks: list, path: Path, rate_hz: float, seconds: float) -> tuple[int, int, float]:
    """Publish at rate_hz ticks/s from 2 threads like Zenoh callbacks; (sent, dropped, max
    write latency s)."""
    n = int(rate_hz * seconds)
    worst = 0.0
    with LogWriter(path) as w:
        ids = [
            w.add_channel(f"strata/ch{k}", f"S{k}", "protobuf", b"schema", "protobuf")
            for k in range(8)
        ]
        start = time.perf_counter()
        for i in range(n):
            due = start + i / rate_hz
            now = time.perf_counter()
            if due > now:
                time.sleep(due - now)
            t = time.time_ns()
            for seq, (k, data) in enumerate(ticks[i % len(ticks)]):
                a = time.perf_counter()
                w.write(ids[k], data, t, t, seq)
                worst = max(worst, time.perf_counter() - a)
        st = w.close()
    return st.messages_received + st.messages_dropped, st.messages_dropped, worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=600, help="ticks for the throughput runs")
    ap.add_argument("--repeat", type=int, default=3, help="throughput runs per writer (best)")
    ap.add_argument("--seconds", type=float, default=3.0, help="length of each paced run")
    args = ap.parse_args()
    ticks = make_ticks(args.ticks)
    n_msgs = sum(len(t) for t in ticks)
    n_bytes = sum(len(d) for t in ticks for _, d in t)
    print(
        f"data: {args.ticks} ticks, {n_msgs} messages, {n_bytes / 1e6:.1f} MB "
        f"(2 images of {len(ticks[0][0][1])} B + 6 small per tick)"
    )
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        # Best of --repeat interleaved runs: the machine is shared, the minimum is the
        # least disturbed measurement of each writer.
        results: dict[str, tuple[float, float | None]] = {}
        for _ in range(args.repeat):
            runs = {
                "raw mcap Writer": (bench_raw(ticks, tmp / "raw.mcap"), None),
                "LogWriter sync": bench_logwriter(ticks, tmp / "sync.mcap", 0),
                "LogWriter queued": bench_logwriter(ticks, tmp / "q.mcap", n_msgs),
            }
            for name, r in runs.items():
                if name not in results or r[0] < results[name][0]:
                    results[name] = r
        raw_s = results["raw mcap Writer"][0]
        print(
            f"{'writer':18} {'MB/s':>8} {'msgs/s':>9} {'ticks/s':>8} {'vs raw':>7} "
            f"{'caller us/msg':>14}"
        )
        for name, (secs, in_write) in results.items():
            caller = f"{in_write / n_msgs * 1e6:.1f}" if in_write is not None else "-"
            print(
                f"{name:18} {n_bytes / secs / 1e6:8.1f} {n_msgs / secs:9.0f} "
                f"{args.ticks / secs:8.0f} {raw_s / secs:7.2f} {caller:>14}"
            )
        size = (tmp / "q.mcap").stat().st_size
        print(f"file: {size / 1e6:.1f} MB ({n_bytes / size:.2f}x zstd)")
        for rate in (150.0, 225.0, 300.0):
            sent, dropped, worst = paced(ticks, tmp / f"p{rate}.mcap", rate, args.seconds)
            print(
                f"paced {rate:.0f} ticks/s for {args.seconds:.0f} s: {sent} messages, "
                f"{dropped} dropped, worst write() {worst * 1e3:.2f} ms"
            )


if __name__ == "__main__":
    main()
