"""The goal's apparent area in each camera against the robot's distance from it (issue 12).

Places the simulated robot ``--distances`` m in front of the goal's centre (lateral
offset 0 and 1 m, facing the goal and turned 60 / 150 degrees) and prints what the
vision reads: the omni goal's area (px) and its centroid's radius from the image's
centre, and the wide camera's area. The figures behind ``[learning.bottom]
omni_range_px`` and docs/evaluation.md ("Six fresh training seeds"): the radius
hardly moves beyond 3.5 m while the area keeps falling.

    python bench/omni_area.py
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import load_config  # noqa: E402
from controller.sim import SimSession  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--distances", default="0.5,0.7,1,1.5,2,2.5,3,3.5,4,5,6,7,8")
    a = ap.parse_args(argv)
    with SimSession(load_config(None, seed=0), 0) as s:
        gx, gy = s.goal_xy()
        print("distance m | lateral m | turned deg | omni area px | omni radius | wide area px")
        for d in (float(x) for x in a.distances.split(",")):
            for lat, dyaw in ((0.0, 0.0), (1.0, 0.0), (0.0, 60.0), (0.0, 150.0)):
                x, y = gx - d, gy + lat
                s.place(x, y, math.atan2(gy - y, gx - x) + math.radians(dyaw))
                s.advance()
                b = s.observe().blobs
                o, w = b["goal_omni"], b["goal_wide"]
                r = math.hypot(o.u - 0.5, o.v - 0.5) if o.visible else math.nan
                print(
                    f"{d:10g} | {lat:9g} | {dyaw:10g} | {o.area_px:12.0f} | {r:11.3f} | "
                    f"{w.area_px if w.visible else 0:12.0f}"
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
