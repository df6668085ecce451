"""The random explorer's torques: the default stream is unchanged, and ``levels_share``
gives straight drives, which uniform pairs almost never do (issue 12, ``strata demo
--seed 23``: no straight drive at the goal from far in 12 min of motion)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.peers.explorer_peer import LEVELS, RandomHold

PERIOD = 1 / 30


def holds(walk: RandomHold, n_ticks: int) -> list[tuple[float, float]]:
    """The torque pair of every hold drawn in ``n_ticks`` counting-up ticks."""
    out, last_until = [], None
    for k in range(n_ticks):
        a = walk.act(k)
        if walk.until_tick != last_until:
            out.append(a)
            last_until = walk.until_tick
    return out


def straight_share(pairs: list[tuple[float, float]]) -> float:
    """Share of holds that drive straight ahead: both wheels near full forward."""
    return float(np.mean([min(p) > 0.9 and abs(p[0] - p[1]) < 0.05 for p in pairs]))


def test_default_stream_is_the_uniform_one() -> None:
    # the draws the explorer always made: a uniform pair, then the hold's duration
    rng = np.random.default_rng(7)
    walk = RandomHold(7, PERIOD, 0.3, 3.0)
    k = 0
    for _ in range(50):
        pair = rng.uniform(-1.0, 1.0, size=2)
        ticks = max(1, round(rng.uniform(0.3, 3.0) / PERIOD))
        for t in range(ticks):
            assert walk.act(k + t) == (float(pair[0]), float(pair[1]))
        k += ticks


def test_levels_give_straight_drives_that_uniform_pairs_do_not() -> None:
    uniform = holds(RandomHold(3, PERIOD, 0.3, 3.0), 30 * 720)
    levels = holds(RandomHold(3, PERIOD, 0.3, 3.0, levels_share=1.0), 30 * 720)
    assert len(uniform) > 300 and len(levels) > 300
    # every pair on the representative grid, each of the 9 about as often (1/9)
    assert all(p[0] in LEVELS and p[1] in LEVELS for p in levels)
    counts = np.array([levels.count((float(a), float(b))) for a in LEVELS for b in LEVELS])
    assert counts.min() > 0.5 * len(levels) / 9
    assert straight_share(levels) > 0.07
    assert straight_share(uniform) < 0.01


def test_levels_share_mixes() -> None:
    pairs = holds(RandomHold(5, PERIOD, 0.3, 3.0, levels_share=0.5), 30 * 1200)
    on_grid = np.mean([p[0] in LEVELS and p[1] in LEVELS for p in pairs])
    assert 0.4 < on_grid < 0.6


def test_levels_share_out_of_range() -> None:
    with pytest.raises(ValueError, match="levels_share"):
        RandomHold(0, PERIOD, 0.3, 3.0, levels_share=1.5)


def test_from_config_reads_the_explorer_table() -> None:
    ex = {"hold_min_s": 0.3, "hold_max_s": 3.0}
    assert RandomHold.from_config(1, PERIOD, ex).levels_share == 0.0
    assert RandomHold.from_config(1, PERIOD, {**ex, "levels_share": 1.0}).levels_share == 1.0
