"""Wall time of ``strata demo`` and of each of its phases, steps per second in each.

    python bench/demo.py [--budget small|default|paper] [--seed N] [--out DIR]
    python bench/demo.py --from DIR     # the same table for a finished `strata demo --out DIR`

Runs the whole demo (peers as processes, recording on), then prints one line per
phase: robot time, wall time, lockstep ticks and ticks/s (for build phases: the
learner's build time and the transitions it swept per second). The machine is
shared: run it alone for figures worth quoting.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.demo.pipeline import BUDGETS, run_demo  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", choices=list(BUDGETS), default="default")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="keep the demo's output here (default: a temporary directory)")
    ap.add_argument(
        "--from", dest="from_dir", help="print the table of a finished demo run instead"
    )
    a = ap.parse_args()
    if a.from_dir:
        out = Path(a.from_dir)
        complete = True
    else:
        out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="strata-bench-demo-"))
        complete = run_demo(out, seed=a.seed, budget=a.budget, progress=False).complete
    rep = json.loads((out / "report.json").read_text())
    wall = float(rep["wall_s"])
    print(
        f"strata demo --budget {rep['budget']} --seed {rep['seed']}: {wall:.1f} s wall in all; "
        f"modules per layer {rep['modules_per_layer']}; task reached {rep.get('task', {}).get('reached')}"
    )
    print(f"{'phase':<10} {'robot s':>8} {'wall s':>8} {'ticks':>7} {'ticks/s':>8}  note")
    for p in rep["phases"]:
        note = p.get("note", "")
        if p["name"].startswith("build"):
            lv = int(p["name"].removeprefix("build"))
            bw, n = rep["build_wall_s"][lv], rep["n_transitions"][lv]
            note = (
                f"build {bw:.1f} s over {n} transitions x {rep['passes'][lv]} pass(es) "
                f"({n * rep['passes'][lv] / max(bw, 1e-9):.0f} transitions/s)"
            )
        tps = p["ticks_per_s"]
        print(
            f"{p['name']:<10} {p['robot_s']:>8.0f} {p['wall_s']:>8.1f} {p['ticks']:>7} "
            f"{tps if tps == tps else 0:>8.0f}  {note}"
        )
    robot = sum(p["robot_s"] for p in rep["phases"])
    ticks = sum(p["ticks"] for p in rep["phases"])
    print(
        f"total: {robot / 60:.1f} min of robot time, {ticks} ticks, {wall:.1f} s wall "
        f"({ticks / wall:.0f} ticks/s overall); output in {out}"
    )
    return 0 if complete else 1


if __name__ == "__main__":
    sys.exit(main())
