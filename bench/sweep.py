"""Sweep throughput: episodes/s in one process and on a two-worker LocalCluster.

    python bench/sweep.py [--starts 6] [--max-s 10] [--budget 20]   # 20+ episodes amortise start-up

Trains one small hierarchy (``--budget`` robot seconds of bottom-layer exploration,
not timed), then runs the same episodes (layered and bottom-only toward "front" from
``--starts`` far starts) twice with an empty episode cache: in this process, and on a
LocalCluster of two single-threaded worker processes (its start-up timed apart).
Prints episodes/s of each, their ratio, the per-task overhead (the workers' wall time
not spent inside the episodes, per episode, and a no-op task's round trip), checks the
two runs gave the same records, and prints the load average beside the figures (on a
machine shared with other work the ratio says little) and the machine's two-process
ceiling (``bench/cpu_ceiling.py``: what two CPU-bound processes do against one; no
two-worker ratio beats it by more than its noise, about +-0.1). Last line:
``episodes_per_s_1=A episodes_per_s_2=B ratio=R ceiling=C``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.cpu_ceiling import ceiling  # noqa: E402
from controller.sweep import engine, report  # noqa: E402
from controller.sweep.config import SweepConfig  # noqa: E402


def _load() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--starts", type=int, default=6)
    ap.add_argument("--max-s", type=float, default=10.0)
    ap.add_argument("--budget", type=float, default=20.0, help="robot s of exploration")
    args = ap.parse_args()
    sc = SweepConfig.from_dict(
        {
            "sweep": {"name": "bench", "seeds": [0], "max_passes": 1},
            "budgets": {"b": [args.budget]},
            "settings": {"default": {}},
            "episodes": {
                "starts": args.starts,
                "max_s": args.max_s,
                "targets": ["front"],
                "strategies": ["layered", "bottom"],
            },
        }
    )
    plan = engine.build_plan(sc)
    n = len(plan.episodes)
    with tempfile.TemporaryDirectory(prefix="strata-bench-sweep-") as d:
        base = Path(d) / "trained"
        t0 = time.monotonic()
        engine.run_plan(
            engine.Plan(plan.trainings, plan.train_meta, [], plan.starts),
            engine.Cache(base),
            progress=False,
        )
        print(
            f"training ({args.budget:g} robot s, not in the figures): {time.monotonic() - t0:.1f} s"
        )

        def fresh(name: str) -> engine.Cache:
            shutil.copytree(base, Path(d) / name)
            return engine.Cache(Path(d) / name)

        print(f"before: {_load()}")
        one_s, two_s, ceil = ceiling()
        print(
            f"this machine's two-process ceiling: {ceil:.2f} (a CPU-bound loop: {one_s:.2f} s "
            f"alone, {two_s:.2f} s for two at once; bench/cpu_ceiling.py)"
        )
        t0 = time.monotonic()
        _, eps1, _ = engine.run_plan(plan, fresh("one"), progress=False)
        w1 = time.monotonic() - t0
        task1 = sum(e["wall_s"] for e in eps1.values())
        t0 = time.monotonic()
        client, cluster = engine.connect(None, 2)
        start = time.monotonic() - t0
        try:
            t0 = time.monotonic()
            noop = [client.submit(int, i, pure=False) for i in range(200)]
            client.gather(noop)
            rt = (time.monotonic() - t0) / 200
            t0 = time.monotonic()
            _, eps2, _ = engine.run_plan(plan, fresh("two"), client=client, progress=False)
            w2 = time.monotonic() - t0
        finally:
            client.close()
            cluster.close()
        task2 = sum(e["wall_s"] for e in eps2.values())
    same = report.strip_wall(eps1) == report.strip_wall(eps2)
    e1, e2 = n / w1, n / w2
    print(f"after: {_load()} (2 cores: {os.cpu_count()} cpus seen)")
    print(f"{n} episodes of <= {args.max_s:g} s; records identical: {same}")
    print(f"one process: {w1:.1f} s wall, {task1:.1f} s in episodes")
    print(
        f"LocalCluster(2): {w2:.1f} s wall ({start:.1f} s start-up not counted), "
        f"{task2:.1f} s in episodes; overhead per episode {(2 * w2 - task2) / n * 1000:.0f} ms "
        f"of worker time, no-op task round trip {rt * 1000:.1f} ms"
    )
    print(
        f"episodes_per_s_1={e1:.3f} episodes_per_s_2={e2:.3f} ratio={e2 / e1:.2f} "
        f"ceiling={ceil:.2f}"
    )


if __name__ == "__main__":
    main()
