"""What keeps the robot at a target once reached: the hold laws measured side by side.

A measurement for docs/evaluation.md ("Holding the target"). From seeded starts
0.8-2 m behind the target pose (lateral +-0.8 m, heading +-17 degrees off the goal),
so every episode reaches quickly, the layered strategy drives until the first
observation within the tolerance; then each law drives for ``--after`` s:

- ``coast``: zero torque (what the task did before);
- ``strategy``: the strategy goes on;
- ``brakeK``: torque -K x the wheel's measured velocity (rad/s; the sim and the
  ODrive report it, the learner peer does not see it);
- ``servo``: :class:`controller.hold.HoldLaw` (the shipped law: a visual servo on the
  target's features, damped by their change per tick);
- ``servo-wheel``: the same servo, damped by the wheels' measured velocity instead.

Per law: episodes reached, held >= hold_s (an unbroken span within the tolerance),
the share of the ticks after the reach within the tolerance, the mean distance from
the target pose at the end and |distance from the goal's centre - the target's|.

    python bench/hold_laws.py --hierarchy H.npz --starts 8
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import load_config
from controller.evaluation.runner import target_state
from controller.hold import HoldJudge, HoldLaw, _clamp
from controller.learning import TaskStrategy, load
from controller.sim import SimSession
from controller.task import DEFAULT_TOL, reached

LAWS = "coast,strategy,brake1,servo,servo-wheel"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hierarchy", required=True)
    ap.add_argument("--starts", type=int, default=8)
    ap.add_argument("--laws", default=LAWS)
    ap.add_argument("--target", default="front")
    ap.add_argument("--after", type=float, default=4.0, help="s of robot time after the reach")
    ap.add_argument("--hold-s", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=7)
    a = ap.parse_args()
    cfg, h = load_config(), load(a.hierarchy)
    with SimSession(cfg) as sim:
        tg = sim.record_target(a.target)
        ts = target_state(h, tg)
        assert tg.pose is not None
        tx, ty, _ = tg.pose
        gx, gy = sim.goal_xy()
        period = sim.period_s
        rng = np.random.default_rng(a.seed)
        starts = []
        for _ in range(a.starts):
            d, lat = rng.uniform(0.8, 2.0), rng.uniform(-0.8, 0.8)
            x, y = tx - d, ty + lat
            starts.append((x, y, math.atan2(gy - y, gx - x) + rng.uniform(-0.3, 0.3)))
        print(
            f"{a.starts} starts behind {a.target}, {a.after:g} s after the reach, hold {a.hold_s:g} s"
        )
        for law in a.laws.split(","):
            rows = []
            for start in starts:
                strat = TaskStrategy(h, ts)
                servo = HoldLaw(tg.features, period, "servo", DEFAULT_TOL)
                judge = HoldJudge.for_seconds(a.hold_s, period)
                sim.place(*start)
                after, inside, tick = 0, 0, 0
                while tick < int(60 / period):
                    f = sim.observe().features
                    ok = reached(f, tg.features, DEFAULT_TOL)
                    judge.update(tick, ok)
                    if judge.reached:
                        after, inside = after + 1, inside + ok
                        if (tick - (judge.first_reach or 0)) * period >= a.after:
                            break
                    ws = sim.hw.drive.state()
                    wl, wr = ws.left.velocity_rad_s, ws.right.velocity_rad_s
                    t: tuple[float, float] | None = None
                    if judge.reached:
                        if law == "coast":
                            t = (0.0, 0.0)
                        elif law.startswith("brake"):
                            k = float(law[5:] or 1.0)
                            t = (-k * wl, -k * wr)
                        elif law == "servo":
                            t = servo.torques(f)
                        elif law == "servo-wheel":
                            e = servo.error(f)
                            if e is not None:
                                turn = _clamp(-5.0 * e[0] - 0.05 * (wr - wl) / 2)
                                fwd = _clamp(-10.0 * e[1] - 0.1 * (wl + wr) / 2)
                                t = (fwd - turn, fwd + turn)
                    if t is None:
                        t = strat.decide(h.cfg.bottom.state(f.views())).torques
                    sim.act(*t)
                    sim.advance()
                    tick += 1
                x, y, _ = sim.pose()
                dg = abs(math.hypot(x - gx, y - gy) - math.hypot(tx - gx, ty - gy))
                rows.append(
                    (
                        judge.reached,
                        judge.held,
                        inside / max(after, 1),
                        math.hypot(x - tx, y - ty),
                        dg,
                    )
                )
            r = [row for row in rows if row[0]]
            print(
                f"{law:12s} reached {len(r)}/{len(rows)}  held {sum(x[1] for x in r)}/{len(rows)}  "
                f"in tolerance after the reach {np.mean([x[2] for x in r]):.2f}  "
                f"end: {np.mean([x[3] for x in r]):.2f} m from the target pose, "
                f"{np.mean([x[4] for x in r]):.2f} m goal-distance error",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
