"""The omni camera's polar grid (``[learning.bottom] omni_grid = "polar"``): known answers,
and nothing changes while it is off."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.learning import LearningConfig, LearningError, bottom_state
from controller.learning.contrib import PolarGrid, block_sizes
from controller.learning.transitions import FeatureFrame, bottom_transitions

RINGS = (0.2, 0.3, 0.4, 0.45)
G = PolarGrid(8, RINGS)  # sectors of 45 degrees


def at(r: float, bearing_deg: float) -> tuple[float, float]:
    """(u, v) at radius r from the image centre, bearing 0 up, + to the left (smaller u)."""
    b = math.radians(bearing_deg)
    return 0.5 - r * math.sin(b), 0.5 - r * math.cos(b)


def dense(g: PolarGrid, u: float, v: float) -> np.ndarray:
    i, w = g.weights(u, v)
    out = np.zeros(g.size)
    np.add.at(out, i, w)
    return out


def test_the_centre_and_below_the_first_ring_are_ring_0() -> None:
    # r = 0: no bearing to speak of; atan2(0, 0) = 0, sector 0 of the innermost ring
    assert G.nearest(0.5, 0.5) == 0
    assert dense(G, 0.5, 0.5)[0] == pytest.approx(1.0)
    # inside the first ring at 90 degrees left: ring 0, sector 2
    assert G.nearest(*at(0.1, 90.0)) == 2
    assert dense(G, *at(0.1, 90.0))[2] == pytest.approx(1.0)


def test_ring_edges_are_nodes_and_between_them_weights_are_linear() -> None:
    for k, r in enumerate(RINGS):
        d = dense(G, *at(r, 0.0))
        assert d[k * 8] == pytest.approx(1.0), k
        assert G.nearest(*at(r, 0.0)) == k * 8
    # a quarter of the way from ring 1 (0.3) to ring 2 (0.4), bearing 0
    d = dense(G, *at(0.325, 0.0))
    assert d[8] == pytest.approx(0.75) and d[16] == pytest.approx(0.25)
    assert G.nearest(*at(0.325, 0.0)) == 8 and G.nearest(*at(0.375, 0.0)) == 16
    # beyond the last ring: the last ring
    assert G.nearest(*at(0.49, 0.0)) == 3 * 8
    assert dense(G, *at(0.49, 0.0))[24] == pytest.approx(1.0)


def test_bearing_wraps_round_from_the_last_sector_to_sector_0() -> None:
    # 10 degrees to the right is bearing 350: between sector 7 (315) and sector 0 (360)
    d = dense(G, *at(0.3, -10.0))
    assert d[8 + 7] == pytest.approx(10 / 45) and d[8 + 0] == pytest.approx(35 / 45)
    assert G.nearest(*at(0.3, -10.0)) == 8
    assert G.nearest(*at(0.3, -30.0)) == 8 + 7
    # 90 degrees left (u < 0.5) is sector 2, 90 right is sector 6, behind is sector 4
    assert G.nearest(*at(0.3, 90.0)) == 10 and G.nearest(*at(0.3, -90.0)) == 14
    assert G.nearest(*at(0.3, 180.0)) == 12


def test_weights_are_four_distinct_nodes_summing_to_one() -> None:
    rng = np.random.default_rng(1)
    for u, v in rng.uniform(-0.1, 1.1, size=(300, 2)):
        i, w = G.weights(u, v)
        assert len(set(i.tolist())) == 4 and w.sum() == pytest.approx(1.0)
        assert (w >= -1e-12).all() and i.min() >= 0 and i.max() < G.size
        assert G.nearest(u, v) == int(i[np.argmax(w)])


def test_a_bad_grid_is_refused() -> None:
    with pytest.raises(LearningError):
        PolarGrid(2, RINGS)
    with pytest.raises(LearningError):
        PolarGrid(8, (0.3, 0.2))
    with pytest.raises(Exception, match="omni_rings"):
        LearningConfig.from_dict({"bottom": {"omni_rings": [0.4, 0.4]}})
    with pytest.raises(Exception, match="omni_grid"):
        LearningConfig.from_dict({"bottom": {"omni_grid": "hex"}})


def test_polar_omni_block_follows_the_square_wide_block() -> None:
    cfg = LearningConfig.from_dict(
        {"bottom": {"omni_grid": "polar", "omni_sectors": 8, "omni_rings": list(RINGS)}}
    ).bottom
    assert block_sizes(cfg.cameras, 9, cfg.polar()) == [81, 32] and cfg.n_states == 113
    s = cfg.state({"wide": (0.5, 0.5), "omni": at(0.4, 0.0)})
    assert s is not None and s.at == (40, 81 + 16)
    assert s.dense(113)[81 + 16] == pytest.approx(0.5) and s.w.sum() == pytest.approx(1.0)
    s = cfg.state({"wide": None, "omni": at(0.45, 90.0)})
    assert s is not None and s.at == (81 + 26,)
    assert cfg.state({"wide": None, "omni": None}) is None


def test_off_by_default_and_then_nothing_changes() -> None:
    b = LearningConfig().bottom
    assert b.omni_grid == "square" and b.polar() is None and b.n_states == 2 * 81
    rng = np.random.default_rng(2)
    frames = []
    for k in range(400):
        views: dict[str, tuple[float, float] | None] = {
            "wide": None if k % 3 else tuple(rng.uniform(0, 1, 2)),  # type: ignore[dict-item]
            "omni": None if k % 17 == 0 else tuple(rng.uniform(0, 1, 2)),  # type: ignore[dict-item]
        }
        frames.append(FeatureFrame(views, tuple(rng.uniform(-1, 1, 2)), 1 / 30))  # type: ignore[arg-type]
        s, ref = b.state(views), bottom_state(views, ("wide", "omni"), 9)
        assert (s is None) == (ref is None)
        if s is not None and ref is not None:
            assert s.at == ref.at and np.array_equal(s.idx, ref.idx)
            assert np.array_equal(s.w, ref.w)
    from controller.learning.transitions import frames_to_transitions

    a = bottom_transitions(frames, b)
    ref_tr = frames_to_transitions(frames)  # the cut as it was, square grids
    assert len(a) > 50
    for f in a.FIELDS:
        assert np.array_equal(getattr(a, f), getattr(ref_tr, f)), f
    # and polar does change them: other states, other cuts
    p = LearningConfig.from_dict({"bottom": {"omni_grid": "polar"}}).bottom
    c = bottom_transitions(frames, p)
    assert c.s_idx.max() >= 162 or len(c) != len(a)
