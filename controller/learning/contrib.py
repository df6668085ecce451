"""Contribution vectors: sparse (indices, weights) over a layer's representative states or actions.

A contribution vector sums to 1 (paper 2.2.1). The bottom layer's states are a
``n x n`` grid of nodes per camera over the normalised image plane (u right, v down,
both in [0, 1]); node ``(k, l)`` of camera ``c`` sits at ``(k/(n-1), l/(n-1))`` and has
index ``c*n*n + l*n + k``. Actions are the 3 x 3 grid of normalised wheel torques
``{-1, 0, 1}^2``; action ``j = 3*i_left + i_right`` is ``(i_left - 1, i_right - 1)``.
Upper layers' states are the normalised pattern of the lower layer's goal activations.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from controller.learning.errors import LearningError

TORQUE_LEVELS = np.array([-1.0, 0.0, 1.0])
#: The 9 representative actions as (left, right) normalised torques.
REP_TORQUES = np.array([[tl, tr] for tl in TORQUE_LEVELS for tr in TORQUE_LEVELS])
N_ACTIONS = len(REP_TORQUES)


@dataclass(frozen=True)
class State:
    """A layer's state: sparse contribution vector plus the representative states it is "at".

    ``idx`` (int64) and ``w`` (float64, sums to 1) list the non-zero contributions;
    ``at`` lists the representative states the robot counts as being at (the nearest
    node in each camera that sees the goal; upper layers: the lower modules that are at
    their goal). A module is rewarded when its goal is in ``at``.
    """

    idx: np.ndarray
    w: np.ndarray
    at: tuple[int, ...]

    def dense(self, n_states: int) -> np.ndarray:
        out = np.zeros(n_states)
        np.add.at(out, self.idx, self.w)
        return out

    @property
    def key(self) -> tuple[int, ...]:
        """What an SMDP cut compares: the nearest representative state(s)."""
        return self.at

    @staticmethod
    def one_hot(i: int) -> State:
        return State(np.array([int(i)], dtype=np.int64), np.array([1.0]), (int(i),))


def member(a: np.ndarray, b: Iterable[int] | np.ndarray) -> np.ndarray:
    """Bool mask of the entries of ``a`` found in ``b`` (np.isin, but fast for short arrays)."""
    b = np.asarray(b if isinstance(b, np.ndarray) else list(b), dtype=np.int64)
    if b.size == 0:
        return np.zeros(np.shape(a), dtype=bool)
    hit: np.ndarray = (np.asarray(a)[:, None] == b[None, :]).any(axis=1)
    return hit


def grid_weights_1d(x: float, n: int) -> tuple[int, float]:
    """Left node index and the weight of the right node for ``x`` in [0, 1] over n nodes."""
    pos = min(max(float(x), 0.0), 1.0) * (n - 1)
    k0 = min(int(math.floor(pos)), n - 2)
    return k0, pos - k0


def grid_weights(u: float, v: float, n: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear weights of the point (u, v) in [0,1]^2 over the 4 surrounding nodes of an n x n grid.

    Returns (indices ``l*n + k``, weights); the 4 indices are distinct and the weights
    sum to 1. Points outside [0,1] are clamped to the border.
    """
    k0, fu = grid_weights_1d(u, n)
    l0, fv = grid_weights_1d(v, n)
    idx = np.array(
        [l0 * n + k0, l0 * n + k0 + 1, (l0 + 1) * n + k0, (l0 + 1) * n + k0 + 1], dtype=np.int64
    )
    w = np.array([(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv])
    return idx, w


def nearest_node(u: float, v: float, n: int = 9) -> int:
    """Index ``l*n + k`` of the grid node nearest to (u, v) (ties go to the lower index)."""
    k = int(math.floor(min(max(float(u), 0.0), 1.0) * (n - 1) + 0.5 - 1e-12))
    l_ = int(math.floor(min(max(float(v), 0.0), 1.0) * (n - 1) + 0.5 - 1e-12))
    return max(0, min(n - 1, l_)) * n + max(0, min(n - 1, k))


def bottom_state(
    views: Mapping[str, tuple[float, float] | None],
    cameras: Iterable[str] = ("wide", "omni"),
    n: int = 9,
) -> State | None:
    """The bottom layer's state from each camera's goal centroid.

    ``views`` maps camera name to the normalised centroid (u, v) of the goal, or None
    when that camera does not see it. Each visible camera's block of bilinear weights is
    scaled by 1/(number of visible cameras). None when no camera sees the goal (the
    state is unknown: no update is made from it).
    """
    cams = tuple(cameras)
    idxs, ws, at = [], [], []
    for c, name in enumerate(cams):
        uv = views.get(name)
        if uv is None:
            continue
        u, v = float(uv[0]), float(uv[1])
        if not (math.isfinite(u) and math.isfinite(v)):
            raise LearningError(f"camera {name!r}: centroid must be finite, got {uv!r}")
        i, w = grid_weights(u, v, n)
        idxs.append(i + c * n * n)
        ws.append(w)
        at.append(c * n * n + nearest_node(u, v, n))
    if not idxs:
        return None
    k = len(idxs)
    return State(np.concatenate(idxs), np.concatenate(ws) / k, tuple(sorted(at)))


def torque_weights(left: float, right: float) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear weights of a normalised torque pair in [-1,1]^2 over the 3 x 3 action grid."""
    if not (math.isfinite(left) and math.isfinite(right)):
        raise LearningError(f"torques must be finite, got ({left!r}, {right!r})")
    i0, fl = grid_weights_1d((left + 1.0) / 2.0, 3)
    j0, fr = grid_weights_1d((right + 1.0) / 2.0, 3)
    idx = np.array(
        [i0 * 3 + j0, i0 * 3 + j0 + 1, (i0 + 1) * 3 + j0, (i0 + 1) * 3 + j0 + 1], dtype=np.int64
    )
    w = np.array([(1 - fl) * (1 - fr), (1 - fl) * fr, fl * (1 - fr), fl * fr])
    return idx, w


def torques_from_weights(a: np.ndarray) -> tuple[float, float]:
    """The torque pair sum_j a_j * a_j of a dense action contribution vector (length 9)."""
    t = np.asarray(a, dtype=float) @ REP_TORQUES
    return float(t[0]), float(t[1])


def pattern_state(
    g: np.ndarray, at: Iterable[int], top_k: int = 4, floor: float = 1e-3
) -> State | None:
    """An upper layer's state: the normalised pattern of lower goal activations ``g``.

    Keeps the ``top_k`` largest activations that are at least ``floor`` and renormalises
    them to sum 1 (the paper's "normalised pattern", sparsified so that updates touch
    few entries). None when no lower module is active (state unknown).
    """
    g = np.asarray(g, dtype=float)
    cand = np.flatnonzero(g >= floor)
    if cand.size == 0:
        return None
    if cand.size > top_k:
        # stable order: strongest first, ties to the lower index, so runs repeat exactly
        order = np.lexsort((cand, -g[cand]))[:top_k]
        cand = np.sort(cand[order])
    w = g[cand]
    return State(cand.astype(np.int64), w / w.sum(), tuple(sorted(int(i) for i in at)))
