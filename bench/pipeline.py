"""Rendered lockstep steps per second of the whole pipeline, and bus latency.

1. The real stack (hal with the PyBullet world, vision, explorer, and optionally the
   recorder), each its own process on loopback: steady-state ticks/s measured from
   the clock messages (the first second is left out), and from the log the frame ->
   command latency (image capture time to the command's arrival at the recorder).
   The backend alone (bench/sim_step.py's measurement: advance + both camera reads,
   in this process) is timed right before and right after the pipeline run, so the
   ratio pipeline / backend alone compares figures of the same load. ``--trace``
   also prints where a tick's time goes, stage by stage, from the peers' monotonic
   marks (controller/peers/ticktrace.py).
2. The bus alone: one process publishes two image-sized payloads (the two cameras)
   per tick, another answers each pair with a command; frame -> command latency
   p50 / p99 with no rendering and no vision, the cost of the Zenoh hops themselves.

    python bench/pipeline.py [--ticks 1500] [--no-record] [--trace] [--compare]

The first run is the default config's; ``--compare`` also runs the pipeline with the
other ``[hal] speculate`` setting (speculating if the default is the serial tick).
Prints one figure per line; the last line is ``steps_per_s=N backend_steps_per_s=K
ratio=R share_in_run=S other_steps_per_s=P other_ratio=Q other_share_in_run=T
steps_per_s_recording=M bus_p50_ms=A bus_p99_ms=B`` (NaN for what was not run).

3. ``--robots 1,2,3`` instead (:func:`multi_robot`): the stack with N robots (and the
   recorder) for each N: the aggregate experience rate (every robot's ticks per wall
   second while all of them run), its ratio to one robot's in the same run and each
   robot's frame -> command latency, and the machine's two-process ceiling
   (``bench/cpu_ceiling.py``); the last line ``robots=2 ticks_per_s=T
   ratio_vs_one=R ceiling=C`` (the largest N if 2 is not among them).
"""

from __future__ import annotations

import argparse
import os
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
from controller.peers import ticktrace  # noqa: E402
from controller.run import PACKAGE_ROOT, mesh, peer_env, run_stack  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sim_step import backend_alone  # noqa: E402


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


def stack(
    ticks: int, record: bool, trace: Path | None = None, speculate: bool | None = None
) -> tuple[float, list[float], list[float]]:
    """(steady ticks/s, frame->command latencies ms, vision process ms); ``trace``: the
    peers write their tick marks there; ``speculate``: ``[hal] speculate`` (None: the
    default's)."""
    cfg = load_config(seed=0)
    if speculate is not None:
        cfg.hal.speculate = speculate
    tmp = Path(tempfile.mkdtemp(prefix="strata-bench-"))
    rec = tmp / "bench.mcap" if record else None
    if trace is not None:
        os.environ[ticktrace.ENV] = str(trace)
    try:
        res = run_stack(
            cfg,
            seconds=ticks * cfg.hal.period_s,
            record=rec,
            progress=False,
            log_dir=tmp / "logs",
        )
    finally:
        os.environ.pop(ticktrace.ENV, None)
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
    from bench.cpu_ceiling import ceiling
    from controller.fleet import check_robots, robot_ids

    for n in counts:
        check_robots(n)
    one_s, two_s, ceil = ceiling()
    print(
        f"this machine's two-process ceiling: {ceil:.2f} (a CPU-bound loop: {one_s:.2f} s "
        f"alone, {two_s:.2f} s for two at once; bench/cpu_ceiling.py): no two-robot ratio "
        "beats it by more than its noise (about +-0.1)"
    )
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
    print(
        f"robots={last} ticks_per_s={rates[last]:.1f} ratio_vs_one={rates[last] / rates[1]:.2f} "
        f"ceiling={ceil:.2f}"
    )


def robot_counts(text: str) -> list[int]:
    try:
        counts = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of robot counts") from None
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: robot counts are whole numbers >= 1")
    return counts


def print_trace(directory: Path, speculating: bool = False) -> float:
    """Where a tick's time goes: each stage's median and mean (us), from the marks.
    Returns the backend's share of the tick in the same run (median render + physics
    over the median tick, both in the hal process: a figure a loaded machine skews
    less than two separate runs)."""
    tr = ticktrace.load_traces(directory)
    skip = "the first 100 left out"
    if speculating:
        print(f"a speculating hal's tick ({len(tr)} ticks traced, {skip}):")
        rows = ticktrace.breakdown(tr, ticktrace.SPECULATING)
        for label, med, mean, _n in rows:
            print(f"  {label:52s} {med:10.1f} {mean:10.1f}")
        by = {r[0]: r[1] for r in rows}
        backend = by["hal: apply guess + physics"] + by["hal: render both cameras"]
        tick = by["the tick"]
    else:
        print(f"where a tick's time goes ({len(tr)} ticks traced, {skip}):")
        print(f"  {'stage':52s} {'median us':>10s} {'mean us':>10s}")
        rows = ticktrace.breakdown(tr, ticktrace.CRITICAL_PATH)
        for label, med, mean, _n in rows:
            print(f"  {label:52s} {med:10.1f} {mean:10.1f}")
        total_med = sum(r[1] for r in rows)
        total_mean = sum(r[2] for r in rows)
        print(f"  {'sum (the tick)':52s} {total_med:10.1f} {total_mean:10.1f}")
        print("  beside the critical path:")
        for label, med, mean, _n in ticktrace.breakdown(tr, ticktrace.BESIDE):
            print(f"  {label:52s} {med:10.1f} {mean:10.1f}")
        by = {r[0]: r[1] for r in rows}
        backend = by["hal: render wide"] + by["hal: render omni"] + by["hal: physics"]
        tick = ticktrace.breakdown(tr, [("tick", "hal.begin", "hal.begin+1")])[0][1]
    share = backend / tick
    print(
        f"  backend's share of the tick in this run (hal's median render + physics "
        f"{backend / 1e3:.2f} ms / median tick {tick / 1e3:.2f} ms): {share:.3f}"
    )
    return share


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
    ap.add_argument("--trace", action="store_true", help="print where a tick's time goes")
    ap.add_argument(
        "--compare",
        action="store_true",
        help="also run the pipeline with the other [hal] speculate setting",
    )
    args = ap.parse_args()
    if args.robots:
        multi_robot(args.robots, args.ticks)
        return
    cfg = load_config(seed=0)
    spec = bool(cfg.hal.speculate)
    n_alone = min(args.ticks, 600)
    before = backend_alone(cfg, n_alone)
    trace_dir = Path(tempfile.mkdtemp(prefix="strata-trace-")) if args.trace else None
    rate, _, _ = stack(args.ticks, record=False, trace=trace_dir)
    after = backend_alone(cfg, n_alone)
    alone = 2.0 / (before.total_s + after.total_s)  # ticks/s over both measurements
    ratio = rate / alone
    mode = "speculating" if spec else "plain"
    print(f"pipeline (hal+vision+explorer, processes, {mode}): {rate:.1f} steps/s")
    print(
        f"backend alone (advance + both cameras, this process, before and after): "
        f"{alone:.1f} steps/s ({before.steps_per_s:.1f} before, {after.steps_per_s:.1f} after)"
    )
    print(f"pipeline / backend alone: {ratio:.3f}")
    share = float("nan")
    if trace_dir is not None:
        share = print_trace(trace_dir, speculating=spec)
    rate_other = ratio_other = share_other = float("nan")
    if args.compare:
        other_dir = Path(tempfile.mkdtemp(prefix="strata-trace-")) if args.trace else None
        rate_other, _, _ = stack(args.ticks, record=False, trace=other_dir, speculate=not spec)
        again = backend_alone(cfg, n_alone)
        alone_other = 2.0 / (after.total_s + again.total_s)
        ratio_other = rate_other / alone_other
        print(
            f"pipeline with [hal] speculate = {str(not spec).lower()}: {rate_other:.1f} "
            f"steps/s; backend alone {alone_other:.1f} steps/s (before and after); "
            f"ratio {ratio_other:.3f}"
        )
        if other_dir is not None:
            share_other = print_trace(other_dir, speculating=not spec)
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
        f"steps_per_s={rate:.1f} backend_steps_per_s={alone:.1f} ratio={ratio:.3f} "
        f"share_in_run={share:.3f} other_steps_per_s={rate_other:.1f} "
        f"other_ratio={ratio_other:.3f} other_share_in_run={share_other:.3f} "
        f"steps_per_s_recording={rate_rec:.1f} "
        f"bus_p50_ms={pct(bus, 50):.3f} bus_p99_ms={pct(bus, 99):.3f}"
    )


if __name__ == "__main__":
    main()
