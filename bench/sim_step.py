"""Cost of one simulator tick: physics, wide render, omni render (+ remap).

Prints ms per tick for each part and the backend's own steps/s (SimHardware.advance
plus reading both cameras, as the hal peer does each tick). Usage:

    python bench/sim_step.py [--ticks 300] [--world FILE.toml] [--truth]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controller.config import load_config  # noqa: E402
from sim_backend.hardware import SimHardware  # noqa: E402


@dataclass
class StepCost:
    """Seconds per tick (wall) of each part, and CPU seconds per tick of the whole."""

    ticks: int
    physics_s: float
    wide_s: float
    omni_s: float
    cpu_s: float

    @property
    def total_s(self) -> float:
        return self.physics_s + self.wide_s + self.omni_s

    @property
    def steps_per_s(self) -> float:
        """The backend alone: ticks per wall second of advance + both camera reads."""
        return 1.0 / self.total_s


def measure(hw: SimHardware, ticks: int, seed: int = 0) -> StepCost:
    """Time ``ticks`` ticks of a connected ``hw`` as the hal peer drives it (apply a
    torque, advance, read both cameras), random torques held 30 ticks."""
    rng = np.random.default_rng(seed)
    t_phys = t_wide = t_omni = 0.0
    torque = (0.0, 0.0)
    cpu0 = time.process_time()
    for i in range(ticks):
        if i % 30 == 0:  # random motion, torques held a second
            torque = tuple(float(x) for x in rng.uniform(-0.6, 0.6, 2))
        hw.drive.apply(*torque)
        t0 = time.perf_counter()
        hw.advance()
        t1 = time.perf_counter()
        hw.cameras["wide"].read()
        t2 = time.perf_counter()
        hw.cameras["omni"].read()
        t3 = time.perf_counter()
        t_phys += t1 - t0
        t_wide += t2 - t1
        t_omni += t3 - t2
    n = max(1, ticks)
    return StepCost(ticks, t_phys / n, t_wide / n, t_omni / n, (time.process_time() - cpu0) / n)


def backend_alone(cfg: Any, ticks: int) -> StepCost:
    """:func:`measure` on a fresh :class:`SimHardware` of ``cfg`` (seed 0)."""
    hw = SimHardware(cfg, seed=0)
    with hw:
        return measure(hw, ticks)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--world", default="", help="world TOML merged over sim_backend/world.toml")
    ap.add_argument("--truth", action="store_true", help="also time ground_truth(vision=True)")
    args = ap.parse_args()
    cfg = load_config(overrides={"sim": {"world": args.world}})
    hw = SimHardware(cfg, seed=0)
    with hw:
        w = hw.world
        m = w.camera_models()
        print(
            f"wide {m['wide'].width}x{m['wide'].height}, omni {m['omni'].width}x{m['omni'].height} "
            f"from {w._omni.n} views of {w._omni.view_w}x{w._omni.view_h}"
        )
        c = measure(hw, args.ticks)
        print(f"physics      {1e3 * c.physics_s:6.2f} ms/tick")
        print(f"wide render  {1e3 * c.wide_s:6.2f} ms/tick")
        print(f"omni render  {1e3 * c.omni_s:6.2f} ms/tick (views + remap)")
        t0 = time.perf_counter()
        atlas = w._render_omni_views()[0]
        t_views = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(100):
            w._omni.remap(atlas)
        print(
            f"  of which remap {1e3 * (time.perf_counter() - t0) / 100:6.3f} ms "
            f"(views {1e3 * t_views:.2f} ms)"
        )
        print(
            f"backend alone {c.steps_per_s:7.1f} steps/s ({1e3 * c.total_s:.2f} ms/tick wall, "
            f"{1e3 * c.cpu_s:.2f} ms/tick CPU: on a shared machine CPU is the steadier figure)"
        )
        if args.truth:
            t0 = time.perf_counter()
            for _ in range(20):
                w.ground_truth(vision=True)
            print(f"ground_truth(vision=True) {1e3 * (time.perf_counter() - t0) / 20:.2f} ms")
        g = hw.ground_truth()
        assert math.isfinite(g["robot"]["x"])


if __name__ == "__main__":
    main()
