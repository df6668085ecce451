"""Small helpers shared by the sim backend tests."""

from __future__ import annotations

import math


def wrap(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi
