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


@dataclass(frozen=True)
class PolarGrid:
    """A polar grid of nodes over the omni image: ``sectors`` bearings x ``len(rings)`` radii.

    The omni image is a disc about its centre (0.5, 0.5): a goal's bearing is its angle
    there and its range is told by its radius, which grows ever more slowly with range
    (facing the goal in the simulator: 0.35 at 1 m, 0.43 at 3 m, 0.45 at 5 m, 0.46 at
    7 m; docs/evaluation.md). A square grid puts 3.3-9 m straight ahead on one node; rings
    at radii fitted to that curve give equal steps of range distinct nodes, and sectors
    keep bearings apart at every range.

    ``rings`` are the nodes' radii (normalised image units, increasing, in [0, 0.75]);
    a radius below the first or above the last counts as that ring. Bearing is 0
    straight up in the image (straight ahead of the robot), increasing to the left
    (smaller u); sector ``j`` is centred on bearing ``2 pi j / sectors`` and the last
    sector wraps round to sector 0. Node ``(ring k, sector j)`` has index
    ``k * sectors + j``. Weights are bilinear in (ring position, bearing).
    """

    sectors: int
    rings: tuple[float, ...]

    def __post_init__(self) -> None:
        r = self.rings
        if self.sectors < 3:
            raise LearningError(f"a polar grid needs at least 3 sectors, got {self.sectors}")
        if len(r) < 2 or any(b <= a for a, b in zip(r, r[1:], strict=False)) or r[0] < 0:
            raise LearningError(f"polar rings must be >= 2 increasing radii >= 0, got {r!r}")

    @property
    def size(self) -> int:
        return self.sectors * len(self.rings)

    def position(self, u: float, v: float) -> tuple[float, float]:
        """(ring position in [0, len(rings) - 1], sector position in [0, sectors))."""
        du, dv = float(u) - 0.5, float(v) - 0.5
        r = math.hypot(du, dv)
        rp = float(np.interp(r, self.rings, np.arange(len(self.rings), dtype=float)))
        # 0 up, + to the left; the centre itself (no bearing) counts as bearing 0
        theta = math.atan2(-du, -dv) % (2.0 * math.pi) if r > 0 else 0.0
        sp = theta / (2.0 * math.pi) * self.sectors
        return rp, (sp if sp < self.sectors else 0.0)

    def weights(self, u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear weights of (u, v) over its 4 surrounding nodes (distinct, summing to 1)."""
        rp, sp = self.position(u, v)
        k0 = min(int(math.floor(rp)), len(self.rings) - 2)
        fr = rp - k0
        j0 = int(math.floor(sp)) % self.sectors
        fs = sp - math.floor(sp)
        j1 = (j0 + 1) % self.sectors
        S = self.sectors
        idx = np.array([k0 * S + j0, k0 * S + j1, (k0 + 1) * S + j0, (k0 + 1) * S + j1], np.int64)
        w = np.array([(1 - fr) * (1 - fs), (1 - fr) * fs, fr * (1 - fs), fr * fs])
        return idx, w

    def nearest(self, u: float, v: float) -> int:
        """Index of the node nearest to (u, v) in (ring position, bearing) (ties: lower)."""
        rp, sp = self.position(u, v)
        k = int(math.floor(rp + 0.5 - 1e-12))
        j = int(math.floor(sp + 0.5 - 1e-12)) % self.sectors
        return k * self.sectors + j


#: the key of a views mapping that carries the omni goal's apparent area: (area px, 0)
AREA_KEY = "omni_area"


@dataclass(frozen=True)
class RangeGrid:
    """A block of ``nodes`` range nodes over the omni goal's apparent area (px), evenly
    spaced in log area from ``lo_px`` to ``hi_px``: the omni centroid's radius barely
    moves beyond 3 m (0.44 at 3.5 m, 0.46 at 7 m) but the goal's area falls from 455 px
    at 3 m to 82 px at 7 m (docs/evaluation.md, "A range block"). 1-D bilinear weights;
    an area outside the bounds counts as the end node."""

    nodes: int
    lo_px: float
    hi_px: float
    #: True: its nearest node counts among the state's nodes (ends SMDP steps)
    cut: bool = False
    #: True: no block of its own; each omni node is split into ``nodes`` range cells
    #: (omni node x range node, weights the product of both), so a far state and a near
    #: one on the same omni node are different states, each one a possible goal
    product: bool = False

    def __post_init__(self) -> None:
        if self.nodes < 2 or not 0 < self.lo_px < self.hi_px:
            raise LearningError(
                f"a range block needs >= 2 nodes and 0 < lo < hi px, got {self.nodes}, "
                f"{self.lo_px}, {self.hi_px}"
            )

    def position(self, area_px: float) -> float:
        """In [0, 1]: 0 at ``lo_px`` (far), 1 at ``hi_px`` (near)."""
        a = max(float(area_px), 1e-9)
        return (math.log(a) - math.log(self.lo_px)) / (math.log(self.hi_px) - math.log(self.lo_px))

    def weights(self, area_px: float) -> tuple[np.ndarray, np.ndarray]:
        k0, f = grid_weights_1d(self.position(area_px), self.nodes)
        return np.array([k0, k0 + 1], np.int64), np.array([1.0 - f, f])

    def nearest(self, area_px: float) -> int:
        pos = min(max(self.position(area_px), 0.0), 1.0) * (self.nodes - 1)
        return int(math.floor(pos + 0.5 - 1e-12))


def bottom_state(
    views: Mapping[str, tuple[float, float] | None],
    cameras: Iterable[str] = ("wide", "omni"),
    n: int = 9,
    omni: PolarGrid | None = None,
    area: RangeGrid | None = None,
) -> State | None:
    """The bottom layer's state from each camera's goal centroid.

    ``views`` maps camera name to the normalised centroid (u, v) of the goal, or None
    when that camera does not see it. Each visible camera's block of bilinear weights is
    scaled by 1/(number of visible cameras). None when no camera sees the goal (the
    state is unknown: no update is made from it). With ``omni`` the camera named
    "omni" has that polar grid's block instead of the ``n x n`` square one (the blocks
    follow each other in camera order: :func:`block_sizes`). With ``area`` and the omni
    goal's area in ``views`` (key :data:`AREA_KEY`) while the omni camera sees it, a
    range block follows the cameras' blocks, weighted as one more camera.
    """
    cams = tuple(cameras)
    idxs, ws, at = [], [], []
    off = 0
    for name, size in zip(cams, block_sizes(cams, n, omni), strict=True):
        base, off = off, off + size
        uv = views.get(name)
        if uv is None:
            continue
        u, v = float(uv[0]), float(uv[1])
        if not (math.isfinite(u) and math.isfinite(v)):
            raise LearningError(f"camera {name!r}: centroid must be finite, got {uv!r}")
        if omni is not None and name == "omni":
            i, w = omni.weights(u, v)
            near = omni.nearest(u, v)
        else:
            i, w = grid_weights(u, v, n)
            near = nearest_node(u, v, n)
        if name == "omni" and area is not None and area.product:
            seen = views.get(AREA_KEY)
            if seen is None:
                raise LearningError(
                    "the omni range product needs the omni goal's area (omni_area) with "
                    "every omni centroid; this stream has none"
                )
            ri, rw = area.weights(float(seen[0]))
            i = (i[:, None] * area.nodes + ri[None, :]).ravel()
            w = (w[:, None] * rw[None, :]).ravel()
            near = near * area.nodes + area.nearest(float(seen[0]))
        idxs.append(i + base)
        ws.append(w)
        at.append(base + near)
    if not idxs:
        return None
    seen = views.get(AREA_KEY)
    if area is not None and not area.product and seen is not None and views.get("omni") is not None:
        # its weights refine the state; its nearest node is no representative state
        # the robot is "at" (not a goal, and no end of an SMDP step: a step that drives
        # on through the far field ends nearer, not at every range node)
        i, w = area.weights(float(seen[0]))
        idxs.append(i + off)
        ws.append(w)
        if area.cut:
            at.append(off + area.nearest(float(seen[0])))
    k = len(idxs)
    return State(np.concatenate(idxs), np.concatenate(ws) / k, tuple(sorted(at)))


def block_sizes(
    cameras: Iterable[str], n: int = 9, omni: PolarGrid | None = None, area: RangeGrid | None = None
) -> list[int]:
    """Number of bottom-layer states per camera, in camera order, then the range
    block's if there is one (their sum: all of them). With the range product the omni
    block holds every (omni node, range node) pair and there is no range block."""
    sizes = [omni.size if omni is not None and c == "omni" else n * n for c in cameras]
    if area is not None and area.product:
        return [s * area.nodes if c == "omni" else s for c, s in zip(cameras, sizes, strict=True)]
    return sizes + ([area.nodes] if area is not None else [])


def node_positions(
    cameras: Iterable[str],
    n: int = 9,
    omni: PolarGrid | None = None,
    area: RangeGrid | None = None,
) -> list[tuple[str, float, float] | None]:
    """Where each bottom state lies on its camera's image plane, by index: (camera,
    u, v) of its node (a polar node at its ring's radius and sector's bearing; the cells
    of a range product at their omni node's place, one after the other); None for a
    range block's nodes, which have no place in an image. What figures of goals use."""
    cams = tuple(cameras)
    out: list[tuple[str, float, float] | None] = []
    for cam in cams:
        if omni is not None and cam == "omni":
            S = omni.sectors
            pts = []
            for i in range(omni.size):
                k, j = divmod(i, S)
                th = 2.0 * math.pi * j / S
                r = omni.rings[k]
                pts.append((0.5 - r * math.sin(th), 0.5 - r * math.cos(th)))
        else:
            pts = [((i % n) / (n - 1), (i // n) / (n - 1)) for i in range(n * n)]
        reps = area.nodes if area is not None and area.product and cam == "omni" else 1
        out += [(cam, u, v) for u, v in pts for _ in range(reps)]
    if area is not None and not area.product:
        out += [None] * area.nodes
    return out


def node_steps(
    a: Iterable[int],
    b: Iterable[int],
    cameras: Iterable[str] = ("wide", "omni"),
    n: int = 9,
    omni: PolarGrid | None = None,
    area: RangeGrid | None = None,
) -> float:
    """How far apart two bottom states' nodes (:attr:`State.at`, one per camera) lie, in
    grid steps: per camera the Euclidean distance of (row, column) on the square grid,
    (ring, sector) on a polar one (sectors wrap round), summed; infinite unless both see
    the goal in the same cameras."""
    cams = tuple(cameras)
    sizes = block_sizes(cams, n, omni, area)
    starts = np.cumsum([0, *sizes])

    def split(at: Iterable[int]) -> dict[int, int]:
        return {int(np.searchsorted(starts, i, side="right")) - 1: int(i) for i in at}

    sa, sb = split(a), split(b)
    if sa.keys() != sb.keys():
        return math.inf
    total = 0.0
    for c, i in sa.items():
        li, lj = i - int(starts[c]), sb[c] - int(starts[c])
        if c >= len(cams):  # the range block: one axis
            total += abs(li - lj)
            continue
        polar = omni is not None and cams[c] == "omni"
        width = omni.sectors if polar and omni is not None else n
        dr = 0
        if cams[c] == "omni" and area is not None and area.product:
            (li, ri), (lj, rj) = divmod(li, area.nodes), divmod(lj, area.nodes)
            dr = ri - rj
        (r1, c1), (r2, c2) = divmod(li, width), divmod(lj, width)
        dc = abs(c1 - c2)
        if polar:
            dc = min(dc, width - dc)
        total += math.hypot(r1 - r2, dc, dr)
    return total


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
