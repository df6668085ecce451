"""Write a PNG of the field and both camera views side by side.

python tools/sim_snapshot.py docs/img/simulator.png [--world FILE] [--seed N]

A docs tool, not product: it draws docs/img/simulator.png.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sim_backend.world import SimWorld, load_world


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    return out


def snapshot(world: SimWorld, height: int = 400) -> np.ndarray:
    """Overview | wide camera | omni camera, each scaled (nearest) to ``height`` rows,
    RGB uint8."""
    parts = [_label(world.render_overview(640, height), "field")]
    for name in ("wide", "omni"):
        img = world.render(name)
        scale = height / img.shape[0]
        big = cv2.resize(
            img, (round(img.shape[1] * scale), height), interpolation=cv2.INTER_NEAREST
        )
        parts.append(_label(big, f"{name} {img.shape[1]}x{img.shape[0]}"))
    gap = np.full((height, 6, 3), 255, np.uint8)
    row = [parts[0]]
    for p in parts[1:]:
        row += [gap, p]
    return np.concatenate(row, axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description="PNG of the sim field and both camera views")
    ap.add_argument("out")
    ap.add_argument("--world", default="")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--pose", type=float, nargs=3, default=[2.2, 0.6, -0.35], metavar=("X", "Y", "YAW_RAD")
    )
    ap.add_argument("--ball", type=float, nargs=2, default=[2.9, 0.25], metavar=("X", "Y"))
    args = ap.parse_args()
    with SimWorld(load_world(args.world or None), args.seed) as w:
        w.place_robot(*args.pose)
        w.place_ball(*args.ball)
        img = snapshot(w)
    if not cv2.imwrite(args.out, img[:, :, ::-1]):
        raise SystemExit(f"could not write {args.out}")
    assert math.isfinite(img.mean())


if __name__ == "__main__":
    main()
