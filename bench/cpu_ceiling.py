"""How far two processes can go on this machine: the parallel ceiling of its cores.

Runs the same CPU-bound pure-Python loop in one process, then in two processes at
once, and prints how much work two do against one in the same wall time. On a
machine of two full cores that is about 2.0; on two hyperthreads of one core, or a VM
whose two vCPUs share one, it is less, and no two-process figure (``bench/sweep.py``'s
episodes/s ratio, ``bench/pipeline.py --robots``'s two-robot ratio) can beat it by more
than the noise of the two measurements (the ceiling itself moves by about +-0.1 from run
to run).
``bench/sweep.py`` and ``bench/pipeline.py --robots`` print it in their own run.

    python bench/cpu_ceiling.py [--seconds 1.5]

Last line: ``one_s=A two_s=B ceiling=C``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time


def _spin(n: int) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i * i % 7
    return time.perf_counter() - t0


def ceiling(seconds: float = 1.5) -> tuple[float, float, float]:
    """(one process's time, two processes' wall time, the work ratio 2 x one / two) for
    a loop sized to take about ``seconds`` alone."""
    n = 1_000_000
    while _spin(n) < 0.1:
        n *= 2
    n = int(n * seconds / max(_spin(n), 1e-3))
    one = _spin(n)
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_spin, [1000, 1000])  # both workers up before the clock starts
        t0 = time.perf_counter()
        pool.map(_spin, [n, n], chunksize=1)
        two = time.perf_counter() - t0
    return one, two, 2 * one / two


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=1.5, help="the loop's length alone")
    a = ap.parse_args()
    one, two, c = ceiling(a.seconds)
    print(f"one process: {one:.2f} s; two at once: {two:.2f} s wall; two do {c:.2f}x one's work")
    print(f"one_s={one:.3f} two_s={two:.3f} ceiling={c:.2f}")


if __name__ == "__main__":
    main()
