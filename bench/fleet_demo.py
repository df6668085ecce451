"""``strata demo --robots N`` against one robot for the same total robot time.

    python bench/fleet_demo.py [--budget small] [--seeds 0,1] [--robots 2] [--out DIR]
    python bench/fleet_demo.py --layer0 [--budget small] [--seeds 0,1,2,3] [--robots 2]

Whole demos (default): for each seed the demo with one robot, then with N (each
exploration's robot time split over the N robots), one after the other; per pair the
wall time of the exploration phases both ran (the same robot time) and of the whole demo, their ratio, the module
counts per layer and whether the task reached its target and held it (``[task] hold_s``). ``--from DIR`` reads the
``DIR/s<seed>-n<robots>`` runs of an earlier call instead of running them (with
``--layer0``: builds layer 0 again from the kept ``data0.npz`` files).

``--layer0``: only the bottom layer's exploration (``explore0``: one robot for the
budget's time vs N robots for 1/N of it each, the demo's seeds and settings) and its
build, done here from the pooled ``data0.npz``: per seed the wall time, transitions,
distinct bottom states the transitions start from and layer 0's module count. Faster,
and the layer every other one rests on.

The last line is ``robots=N explore_wall_ratio=R explore_wall_ci=LO-HI modules_ratio=M
modules_ci=LO-HI held=A/B held_one=C/B`` (means over the seeds of N robots over one: the
exploration's wall time, layer 0's modules; each ``_ci`` a 95 % bootstrap interval of
that mean, the seed the unit; the seeds whose task was reached and held with N robots,
and with one). The machine is shared: say its load (``uptime``)
with the figures. ``bench/build_order.py`` on the kept ``data0.npz`` files says how much
of a count is the build's sweep order rather than the data.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import learning_config  # noqa: E402
from controller.demo.pipeline import BUDGETS, demo_config, run_demo  # noqa: E402
from controller.learning import Hierarchy  # noqa: E402
from controller.learning.transition_store import load_transitions  # noqa: E402
from controller.run import run_stack  # noqa: E402


def whole(out: Path, seed: int, budget: str, robots: int, run: bool) -> dict[str, Any]:
    d = out / f"s{seed}-n{robots}"
    if run:
        t0 = time.monotonic()
        run_demo(d, seed=seed, budget=budget, progress=False, robots=robots)
        print(f"  seed {seed}, {robots} robot(s): {time.monotonic() - t0:.0f} s wall", flush=True)
    meta = json.loads((d / "run.json").read_text())
    rep = json.loads((d / "report.json").read_text())
    phases = meta["phases"]
    task = rep.get("task") or {}
    return {
        "explore": {p["name"]: p["wall_s"] for p in phases if p["name"].startswith("explore")},
        "wall_s": float(meta["wall_s"]),
        "counts": rep["modules_per_layer"],
        "reached": bool(task.get("reached")),
        "held": bool(task.get("held")),
    }


def task_text(r: dict[str, Any]) -> str:
    """A whole demo's task: held (reached); "-" for a layer-0 run."""
    return f"{r['held']} ({r['reached']})" if "held" in r else "-"


def bootstrap_ci(x: np.ndarray, n_boot: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """A 95 % percentile bootstrap interval of the mean of ``x`` (seeded: the same
    figures print the same interval)."""
    if len(x) < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), size=(n_boot, len(x)))].mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def layer0(out: Path, seed: int, budget: str, robots: int, run: bool = True) -> dict[str, Any]:
    """explore0 as the demo runs it (phase 1's seed), then layer 0 built here; with
    ``run`` False the kept ``data0.npz`` is built again (its wall time from ``row.json``
    if the run wrote one)."""
    b = BUDGETS[budget]
    d = out / f"layer0-s{seed}-n{robots}"
    cfg = demo_config(seed, b)
    cfg.seed = cfg.learning.seed = seed * 100 + 1
    wall = float("nan")
    if run:
        t0 = time.monotonic()
        args = ["--mode", "explore", "--level", "0", "--data-out", str(d / "data0.npz")]
        res = run_stack(
            cfg,
            seconds=b.explore(0) / robots,
            record=None,
            controller="learner",
            controller_args=[*args, "--vision-timeout", "6"],
            log_dir=d / "logs",
            progress=False,
            robots=robots,
        )
        wall = time.monotonic() - t0
        if not res.ok:
            raise SystemExit(f"explore0 failed: {res.exit_codes}; logs in {d / 'logs'}")
    elif (d / "row.json").is_file():
        wall = float(json.loads((d / "row.json").read_text())["explore_wall_s"])
    tr = load_transitions(d / "data0.npz")
    h = Hierarchy(learning_config(cfg, seed=seed * 100 + 2))  # build0's seed in the demo
    rep = h.build_layer(0, tr, max_passes=b.max_passes)
    nearest = tr.s_idx[np.arange(len(tr)), np.argmax(tr.s_w, 1)]
    row = {
        "explore_wall_s": wall,
        "transitions": len(tr),
        "states": int(len(np.unique(nearest))),
        "counts": [rep.n_modules],
    }
    if run:
        (d / "row.json").write_text(json.dumps(row))
    print(f"  seed {seed}, {robots} robot(s): {json.dumps(row)}", flush=True)
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", choices=list(BUDGETS), default="small")
    ap.add_argument("--seeds", default="0,1", help="comma-separated seeds (default 0,1)")
    ap.add_argument("--robots", type=int, default=2)
    ap.add_argument("--out", help="keep the runs here (default: a temporary directory)")
    ap.add_argument("--from", dest="from_dir", help="read the runs of an earlier call")
    ap.add_argument("--layer0", action="store_true", help="explore0 and layer 0 only")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",") if s.strip()]
    out = Path(a.from_dir or a.out or tempfile.mkdtemp(prefix="strata-bench-fleet-"))
    rows: list[tuple[int, dict[str, Any], dict[str, Any]]] = []
    for seed in seeds:
        if a.layer0:
            one, many = (layer0(out, seed, a.budget, n, not a.from_dir) for n in (1, a.robots))
        else:
            one, many = (whole(out, seed, a.budget, n, not a.from_dir) for n in (1, a.robots))
            # the same robot time: the exploration phases both ran (a run that builds
            # another layer explores once more)
            both = [k for k in one["explore"] if k in many["explore"]]
            one["explore_wall_s"] = sum(one["explore"][k] for k in both)
            many["explore_wall_s"] = sum(many["explore"][k] for k in both)
        rows.append((seed, one, many))
    print(
        f"| seed | explore wall s, 1 / {a.robots} robots | ratio | modules, 1 robot | "
        f"modules, {a.robots} robots | task held (reached), 1 / {a.robots} |"
    )
    print("|---|---|---|---|---|---|")
    for seed, one, many in rows:
        reach = f"{task_text(one)} / {task_text(many)}"
        print(
            f"| {seed} | {one['explore_wall_s']:.1f} / {many['explore_wall_s']:.1f} | "
            f"{many['explore_wall_s'] / one['explore_wall_s']:.2f} | "
            f"{' / '.join(map(str, one['counts']))} | {' / '.join(map(str, many['counts']))} | "
            f"{reach} |"
        )
    walls = np.array([m["explore_wall_s"] / o["explore_wall_s"] for _, o, m in rows])
    wlo, whi = bootstrap_ci(walls)
    ratios = np.array([m["counts"][0] / o["counts"][0] for _, o, m in rows])
    lo, hi = bootstrap_ci(ratios)
    held = sum(1 for _, _, m in rows if m.get("held"))
    held_one = sum(1 for _, o, _ in rows if o.get("held"))
    print(
        f"robots={a.robots} explore_wall_ratio={walls.mean():.2f} "
        f"explore_wall_ci={wlo:.2f}-{whi:.2f} "
        f"modules_ratio={ratios.mean():.2f} modules_ci={lo:.2f}-{hi:.2f} "
        f"held={held if not a.layer0 else '-'}/{len(rows)} "
        f"held_one={held_one if not a.layer0 else '-'}/{len(rows)}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
