"""Rendered lockstep steps per second of the whole pipeline, and bus latency.

1. The real stack (hal with the PyBullet world, vision, explorer, and optionally the
   recorder), each its own process on loopback: steady-state ticks/s measured from
   the clock messages (the first second is left out), and from the log the frame ->
   command latency (image capture time to the command's arrival at the recorder).
2. The bus alone: one process publishes two image-sized payloads (the two cameras)
   per tick, another answers each pair with a command; frame -> command latency
   p50 / p99 with no rendering and no vision, the cost of the Zenoh hops themselves.

    python bench/pipeline.py [--ticks 1500] [--no-record]

Prints one figure per line; the last line is
``steps_per_s=N steps_per_s_recording=M bus_p50_ms=A bus_p99_ms=B``.

3. ``--robots 1,2,3`` instead (:func:`multi_robot`): the stack with N robots (and the
   recorder) for each N: the aggregate experience rate (every robot's ticks per wall
   second while all of them run), its ratio to one robot's in the same run and each
   robot's frame -> command latency; the last line ``robots=2 ticks_per_s=T
   ratio_vs_one=R`` (the largest N if 2 is not among them).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controller import messages  # noqa: E402
from controller.bus import Node  # noqa: E402
from controller.config import load_config  # noqa: E402
from controller.run import PACKAGE_ROOT, mesh, peer_env, run_stack  # noqa: E402


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


def stack(ticks: int, record: bool) -> tuple[float, list[float], list[float]]:
    """(steady ticks/s, frame->command latencies ms, vision process ms)."""
    cfg = load_config(seed=0)
    tmp = Path(tempfile.mkdtemp(prefix="strata-bench-"))
    rec = tmp / "bench.mcap" if record else None
    # Clock arrival times, taken by a watcher of our own in this process.
    res = run_stack(
        cfg,
        seconds=ticks * cfg.hal.period_s,
        record=rec,
        progress=False,
        log_dir=tmp / "logs",
    )
    if not res.ok:
        raise SystemExit(f"pipeline failed: {res.exit_codes}; logs in {tmp / 'logs'}")
    lat: list[float] = []
    proc: list[float] = []
    rate = res.steady_ticks_per_s
    if rec is not None:
        from mcap.reader import make_reader

        from controller.mcaplog.reader import wall_times

        # a simulated run's log is in robot time; the wall times are kept beside it
        walls = wall_times(rec)
        frame_t: dict[int, int] = {}
        with rec.open("rb") as f:
            for _s, ch, msg in make_reader(f).iter_messages():
                log_t, pub_t = walls.get((ch.topic, msg.sequence), (msg.log_time, msg.publish_time))
                if ch.topic.endswith("camera/wide/image"):
                    frame_t[msg.sequence] = pub_t
                elif ch.topic.endswith("wheels/command") and msg.sequence in frame_t:
                    lat.append((log_t - frame_t[msg.sequence]) / 1e6)
                elif ch.topic.endswith("vision/goal"):
                    proc.append(messages.decode("vision/goal", msg.data).process_ms)
    return rate, lat, proc


ECHO = r"""
import sys, time
from controller import messages
from controller.bus import Node, bus_from_args
node = Node("echo", "r0", bus_from_args(sys.argv[1], sys.argv[2], None))
with node:
    pub = node.publisher("wheels/command")
    seen = {}
    def on_img(cam):
        def h(msg, seq, stamp):
            s = seen.setdefault(seq, set()); s.add(cam)
            if len(s) == 2:
                del seen[seq]
                pub.put(messages.WheelCommand(tick=seq, left=0.1, right=0.1), seq=seq, stamp_ns=stamp)
        return h
    for cam in ("wide", "omni"):
        node.subscribe(f"camera/{cam}/image", on_img(cam))
    node.announce()
    time.sleep(float(sys.argv[3]))
"""


def bus_alone(ticks: int) -> list[float]:
    buses = mesh(["cam", "echo"])
    e = buses["echo"]
    proc = subprocess.Popen(
        [sys.executable, "-c", ECHO, ",".join(e.listen), ",".join(e.connect), str(30 + ticks / 50)],
        env=peer_env(),
        cwd=PACKAGE_ROOT,
    )
    lat: list[float] = []
    try:
        with Node("cam", "r0", buses["cam"]) as node:
            got: dict[int, int] = {}
            node.subscribe(
                "wheels/command", lambda m, seq, stamp: got.__setitem__(seq, time.time_ns())
            )
            pubs = {c: node.publisher(f"camera/{c}/image") for c in ("wide", "omni")}
            if node.wait_for_peers(["echo"], 20.0):
                raise SystemExit("echo peer did not come up")
            time.sleep(0.3)
            imgs = {
                "wide": np.zeros((48, 64, 3), np.uint8),
                "omni": np.zeros((128, 128, 3), np.uint8),
            }
            for k in range(ticks):
                t = time.time_ns()
                for c, pub in pubs.items():
                    pub.put(messages.image_message(imgs[c], t, c), seq=k, stamp_ns=t)
                deadline = time.monotonic() + 1.0
                while k not in got and time.monotonic() < deadline:
                    time.sleep(0.00005)
                if k in got:
                    lat.append((got[k] - t) / 1e6)
    finally:
        proc.terminate()
        proc.wait()
    return lat


def fleet_rates(
    rec: Path, robots: list[str], skip_s: float = 1.0
) -> tuple[float, dict[str, list[float]]]:
    """From a robot-time log's wall-time table: the aggregate ticks/s while every robot
    runs (from the last robot's first clock + ``skip_s`` to the first robot's last
    clock: start-up and a robot finishing first left out) and each robot's frame ->
    command latencies, ms (capture to the command's arrival at the recorder)."""
    from controller.mcaplog.reader import wall_times

    walls = wall_times(rec)
    clocks = {
        r: sorted(t for (k, _), (t, _) in walls.items() if k == f"strata/{r}/clock") for r in robots
    }
    start = max(c[0] for c in clocks.values()) + skip_s * 1e9
    end = min(c[-1] for c in clocks.values())
    n = sum(sum(1 for t in c if start <= t <= end) for c in clocks.values())
    rate = n / ((end - start) / 1e9) if end > start else float("nan")
    lat: dict[str, list[float]] = {}
    for r in robots:
        frames = {
            s: pt for (k, s), (_, pt) in walls.items() if k == f"strata/{r}/camera/wide/image"
        }
        lat[r] = [
            (lt - frames[s]) / 1e6
            for (k, s), (lt, _) in walls.items()
            if k == f"strata/{r}/wheels/command" and s in frames
        ]
    return rate, lat


def multi_robot(counts: list[int], ticks: int) -> None:
    """Item 3 of the module docstring: N robots for each N in ``counts`` (and one, the
    reference, if not among them), ``ticks`` each, with the recorder."""
    from controller.fleet import check_robots, robot_ids

    for n in counts:
        check_robots(n)
    rates: dict[int, float] = {}
    for n in sorted({1, *counts}):
        cfg = load_config(seed=0)
        tmp = Path(tempfile.mkdtemp(prefix=f"strata-bench-{n}-"))
        res = run_stack(
            cfg,
            seconds=ticks * cfg.hal.period_s,
            record=tmp / "bench.mcap",
            progress=False,
            log_dir=tmp / "logs",
            robots=n,
        )
        if not res.ok:
            raise SystemExit(f"{n} robots failed: {res.exit_codes}; logs in {tmp / 'logs'}")
        ids = robot_ids(n)
        rates[n], lat = fleet_rates(tmp / "bench.mcap", ids)
        ratio = rates[n] / rates[1]
        print(
            f"{n} robot(s), {ticks} ticks each, with the recorder: {rates[n]:.1f} ticks/s "
            f"aggregate, {ratio:.2f}x one robot"
        )
        for r in ids:
            print(
                f"  {r}: frame -> command p50 {pct(lat[r], 50):.2f} ms, "
                f"p99 {pct(lat[r], 99):.2f} ms ({len(lat[r])} ticks)"
            )
    last = 2 if 2 in counts else max(counts)
    print(f"robots={last} ticks_per_s={rates[last]:.1f} ratio_vs_one={rates[last] / rates[1]:.2f}")


def robot_counts(text: str) -> list[int]:
    try:
        counts = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of robot counts") from None
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: robot counts are whole numbers >= 1")
    return counts


def main() -> None:
    ap = argparse.ArgumentParser(description="pipeline steps/s and bus latency")
    ap.add_argument("--ticks", type=int, default=1500)
    ap.add_argument("--no-record", action="store_true", help="skip the run with the recorder")
    ap.add_argument(
        "--robots",
        type=robot_counts,
        metavar="N,M,...",
        help="instead: the stack with N robots for each N (multi_robot), --ticks per robot",
    )
    args = ap.parse_args()
    if args.robots:
        multi_robot(args.robots, args.ticks)
        return
    rate, _, _ = stack(args.ticks, record=False)
    print(f"pipeline (hal+vision+explorer, processes): {rate:.1f} steps/s")
    rate_rec = float("nan")
    if not args.no_record:
        rate_rec, lat, proc = stack(args.ticks, record=True)
        print(f"pipeline + recorder: {rate_rec:.1f} steps/s")
        print(
            f"frame -> command latency (capture to command at the recorder): "
            f"p50 {pct(lat, 50):.2f} ms, p99 {pct(lat, 99):.2f} ms"
        )
        print(f"vision processing per tick: mean {statistics.fmean(proc):.2f} ms")
    bus = bus_alone(min(args.ticks, 2000))
    print(
        f"bus alone, frame pair -> command round trip: p50 {pct(bus, 50):.3f} ms, "
        f"p99 {pct(bus, 99):.3f} ms over {len(bus)} ticks"
    )
    print(
        f"steps_per_s={rate:.1f} steps_per_s_recording={rate_rec:.1f} "
        f"bus_p50_ms={pct(bus, 50):.3f} bus_p99_ms={pct(bus, 99):.3f}"
    )


if __name__ == "__main__":
    main()
