"""Contribution vectors and eqs. (1)-(3) against brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from controller.learning import (
    REP_TORQUES,
    LearningError,
    State,
    bottom_state,
    grid_weights,
    nearest_node,
    pattern_state,
    torque_weights,
    torques_from_weights,
)
from controller.learning.layer import Layer


def node_uv(i: int, n: int = 9) -> tuple[float, float]:
    return (i % n) / (n - 1), (i // n) / (n - 1)


def test_grid_weights_sum_to_one_and_are_exact_at_nodes() -> None:
    rng = np.random.default_rng(0)
    for u, v in rng.uniform(-0.1, 1.1, size=(200, 2)):
        idx, w = grid_weights(u, v)
        assert w.sum() == pytest.approx(1.0)
        assert (w >= 0).all() and len(set(idx.tolist())) == 4
    for i in range(81):
        idx, w = grid_weights(*node_uv(i))
        dense = np.zeros(81)
        dense[idx] = w
        assert dense[i] == pytest.approx(1.0) and dense.sum() == pytest.approx(1.0)
        assert nearest_node(*node_uv(i)) == i


def test_grid_weights_interpolate_linearly_between_nodes() -> None:
    # bilinear weights reproduce any function f = a + b u + c v + d u v exactly
    a, b, c, d = 0.3, -1.2, 2.0, 0.7
    f_nodes = np.array([a + b * u + c * v + d * u * v for u, v in (node_uv(i) for i in range(81))])
    rng = np.random.default_rng(1)
    for u, v in rng.uniform(0, 1, size=(100, 2)):
        idx, w = grid_weights(u, v)
        assert w @ f_nodes[idx] == pytest.approx(a + b * u + c * v + d * u * v, abs=1e-12)
    # halfway between two nodes along u: half each
    idx, w = grid_weights(1.5 / 8, 2 / 8)
    dense = np.zeros(81)
    dense[idx] = w
    assert dense[2 * 9 + 1] == pytest.approx(0.5) and dense[2 * 9 + 2] == pytest.approx(0.5)


def test_bottom_state_scales_each_visible_camera_and_unknown_is_none() -> None:
    s = bottom_state({"wide": (0.5, 0.5), "omni": (0.25, 1.0)})
    assert s.w.sum() == pytest.approx(1.0)
    dense = s.dense(162)
    assert dense[:81].sum() == pytest.approx(0.5) and dense[81:].sum() == pytest.approx(0.5)
    assert dense[4 * 9 + 4] == pytest.approx(0.5)  # wide at its centre node
    assert dense[81 + 8 * 9 + 2] == pytest.approx(0.5)  # omni at node (2, 8)
    assert s.at == (40, 81 + 74)
    one = bottom_state({"wide": None, "omni": (0.0, 0.0)})
    assert one.dense(162)[81] == pytest.approx(1.0) and one.at == (81,)
    assert bottom_state({"wide": None, "omni": None}) is None
    with pytest.raises(LearningError):
        bottom_state({"wide": (float("nan"), 0.2)})


def test_torque_weights_are_bilinear_over_the_3x3_grid() -> None:
    for j, (tl, tr) in enumerate(REP_TORQUES):
        idx, w = torque_weights(tl, tr)
        dense = np.zeros(9)
        dense[idx] = w
        assert dense[j] == pytest.approx(1.0)
    idx, w = torque_weights(0.5, -0.25)
    dense = np.zeros(9)
    dense[idx] = w
    assert dense.sum() == pytest.approx(1.0)
    assert torques_from_weights(dense) == pytest.approx((0.5, -0.25))


def test_pattern_state_keeps_top_k_and_normalises() -> None:
    g = np.array([0.1, 0.9, 0.0, 0.5, 0.3, 0.0005])
    s = pattern_state(g, at=[1], top_k=2, floor=1e-3)
    assert (
        s.idx.tolist() == [1, 3] and s.w == pytest.approx([0.9 / 1.4, 0.5 / 1.4]) and s.at == (1,)
    )
    assert pattern_state(np.zeros(4), at=[]) is None


def brute(Q: np.ndarray, ws: np.ndarray) -> tuple[np.ndarray, float]:
    """Eqs. (2) and (3) written out as sums over every representative state and action."""
    n, m = Q.shape
    astar = np.zeros(m)
    for i in range(n):
        e = np.zeros(m)
        e[int(np.argmax(Q[i]))] = 1.0
        astar += ws[i] * e
    maxq = sum(ws[i] * astar[j] * Q[i, j] for i, j in itertools.product(range(n), range(m)))
    return astar, maxq


def test_eq1_eq2_eq3_agree_with_brute_force() -> None:
    rng = np.random.default_rng(2)
    L = Layer(162, 9)
    for g in (3, 50, 140):
        L.add_module(g)
    L.Q[:] = rng.uniform(-0.2, 1.0, size=L.Q.shape)
    for _ in range(20):
        views = {"wide": tuple(rng.uniform(0, 1, 2)), "omni": tuple(rng.uniform(0, 1, 2))}
        s = bottom_state(views)
        ws = s.dense(162)
        a_idx, a_w = torque_weights(*rng.uniform(-1, 1, 2))
        wa = np.zeros(9)
        wa[a_idx] = a_w
        q1 = L.q_value(s, a_idx, a_w)
        astar = L.greedy(s)
        maxq = L.max_q(s)
        for m in range(3):
            assert q1[m] == pytest.approx(ws @ L.Q[m] @ wa)  # eq. (1)
            b_astar, b_maxq = brute(L.Q[m], ws)
            np.testing.assert_allclose(astar[m], b_astar, atol=1e-12)  # eq. (2)
            assert maxq[m] == pytest.approx(b_maxq)  # eq. (3)
    # a one-hot state: a* is the argmax action and max Q the row maximum
    s = State.one_hot(7)
    assert L.max_q(s) == pytest.approx(L.Q[:, 7].max(axis=1))
