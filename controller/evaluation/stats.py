"""Small statistics for the evaluation's rates."""

from __future__ import annotations

import math


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a rate of ``k`` successes in ``n`` trials, as
    fractions (lo, hi) in [0, 1]; ``z`` 1.96 gives 95 %. With n = 0: (0, 1), the rate
    being unknown. Unlike the normal approximation it stays inside [0, 1] and is not
    empty at k = 0 or k = n (Wilson 1927; Brown, Cai & DasGupta 2001)."""
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 0.0, 1.0
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # exact at the ends (the formula's rounding may leave 1e-17 past them)
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def rate_text(k: int, n: int) -> str:
    """``"75 % (30-95)"``: the rate and its Wilson 95 % interval, in percent."""
    lo, hi = wilson(k, n)
    rate = "-" if n == 0 else f"{100 * k / n:.0f} %"
    return f"{rate} ({100 * lo:.0f}-{100 * hi:.0f})"
