"""Transitions as arrays, and the cut of a per-frame stream into them.

A transition is (state s, action a, next state s', duration in seconds). The SMDP
cut (ALGORITHM.md 8) holds one transition while the nearest representative state and
the action stay the same, up to a maximum duration; the per-frame cut makes one
transition per frame. The same code serves the peer (live) and ``strata train --log``
(offline), so both produce identical transitions from identical data.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from controller.learning.contrib import PolarGrid, RangeGrid, State, bottom_state, torque_weights
from controller.learning.errors import LearningError

if TYPE_CHECKING:
    from controller.learning.config import BottomConfig


@dataclass
class Transitions:
    """A batch of N transitions, each contribution padded to a fixed width with weight 0.

    ``s_idx, s_w`` (N, Ks); ``a_idx, a_w`` (N, Ka); ``s2_idx, s2_w`` (N, Ks2);
    ``s2_at`` (N, C) representative states s' is at, -1 padded; ``dt`` (N,) seconds.
    """

    s_idx: np.ndarray
    s_w: np.ndarray
    a_idx: np.ndarray
    a_w: np.ndarray
    s2_idx: np.ndarray
    s2_w: np.ndarray
    s2_at: np.ndarray
    dt: np.ndarray

    FIELDS = ("s_idx", "s_w", "a_idx", "a_w", "s2_idx", "s2_w", "s2_at", "dt")

    def __len__(self) -> int:
        return int(self.dt.shape[0])

    @classmethod
    def empty(cls) -> Transitions:
        z = np.zeros((0, 1))
        zi = np.zeros((0, 1), dtype=np.int64)
        return cls(zi, z, zi, z, zi, z, zi - 1, np.zeros(0))

    @classmethod
    def from_list(
        cls, items: Sequence[tuple[State, tuple[np.ndarray, np.ndarray], State, float]]
    ) -> Transitions:
        """From (s, (a_idx, a_w), s', dt) tuples."""
        if not items:
            return cls.empty()

        def pad(rows: list[np.ndarray], fill: float, dtype: type) -> np.ndarray:
            width = max(1, max(len(r) for r in rows))
            out: np.ndarray = np.full((len(rows), width), fill, dtype=dtype)
            for n, r in enumerate(rows):
                out[n, : len(r)] = r
            return out

        s = [it[0] for it in items]
        a = [it[1] for it in items]
        s2 = [it[2] for it in items]
        return cls(
            s_idx=pad([x.idx for x in s], 0, np.int64),
            s_w=pad([x.w for x in s], 0.0, np.float64),
            a_idx=pad([x[0] for x in a], 0, np.int64),
            a_w=pad([x[1] for x in a], 0.0, np.float64),
            s2_idx=pad([x.idx for x in s2], 0, np.int64),
            s2_w=pad([x.w for x in s2], 0.0, np.float64),
            s2_at=pad([np.array(x.at, dtype=np.int64) for x in s2], -1, np.int64),
            dt=np.array([float(it[3]) for it in items]),
        )

    def concat(self, other: Transitions) -> Transitions:
        if len(self) == 0:
            return other
        if len(other) == 0:
            return self

        def cat(x: np.ndarray, y: np.ndarray, fill: float) -> np.ndarray:
            w = max(x.shape[1], y.shape[1])

            def widen(z: np.ndarray) -> np.ndarray:
                if z.shape[1] == w:
                    return z
                return np.concatenate(
                    [z, np.full((z.shape[0], w - z.shape[1]), fill, dtype=z.dtype)], 1
                )

            return np.concatenate([widen(x), widen(y)], 0)

        return Transitions(
            *(
                cat(getattr(self, f), getattr(other, f), -1 if f == "s2_at" else 0)
                if f != "dt"
                else np.concatenate([self.dt, other.dt])
                for f in self.FIELDS
            )
        )

    def subset(self, sel: np.ndarray | slice) -> Transitions:
        return Transitions(*(getattr(self, f)[sel] for f in self.FIELDS))

    def visits(self) -> dict[tuple[int, ...], int]:
        """How many transitions end at each representative state s' is at (one nearest
        node per camera that saw the goal, as :attr:`State.at`): what the exploration
        saw, and how often."""
        rows, counts = np.unique(self.s2_at, axis=0, return_counts=True)
        return {
            tuple(int(x) for x in r if x >= 0): int(c) for r, c in zip(rows, counts, strict=True)
        }

    def reached(self, goals: np.ndarray) -> np.ndarray:
        """(N, M) bool: transition n ends at module m's goal (reward 1, terminal)."""
        hit: np.ndarray = (self.s2_at[:, :, None] == np.asarray(goals)[None, None, :]).any(axis=1)
        return hit

    def state(self, n: int, which: str = "s2") -> State:
        """Transition n's start (``"s"``) or end (``"s2"``) state as a :class:`State`."""
        idx, w = (self.s2_idx[n], self.s2_w[n]) if which == "s2" else (self.s_idx[n], self.s_w[n])
        keep = w > 0
        at = tuple(int(x) for x in self.s2_at[n] if x >= 0) if which == "s2" else ()
        return State(idx[keep], w[keep], at)

    def check(self, n_states: int, n_actions: int) -> None:
        """Raise LearningError unless every index fits a layer of that size."""
        for f, hi in (("s_idx", n_states), ("s2_idx", n_states), ("a_idx", n_actions)):
            x = getattr(self, f)
            if x.size and (x.min() < 0 or x.max() >= hi):
                raise LearningError(f"transitions.{f} out of range [0, {hi}) for this layer")
        if self.dt.size and (not np.all(np.isfinite(self.dt)) or self.dt.min() < 0):
            raise LearningError("transition durations must be finite and >= 0 s")


def cut(
    states: Sequence[State | None],
    actions: Sequence[tuple[np.ndarray, np.ndarray]],
    keys: Sequence[tuple[float, ...]],
    dts: Sequence[float],
    *,
    mode: str = "smdp",
    max_step_s: float = 3.0,
    action_tol: float = 1e-6,
) -> Transitions:
    """Cut a per-frame stream into transitions.

    Frame k has state ``states[k]`` (None: unknown), then the action ``actions[k]``
    (contribution vector) whose raw value is ``keys[k]`` is held for ``dts[k]`` seconds.
    ``mode="smdp"``: a transition starts at frame k and ends at the first later frame
    whose nearest representative state differs, whose action differs by more than
    ``action_tol``, or where ``max_step_s`` has elapsed. ``mode="frame"``: one
    transition per frame. A transition that starts or ends in an unknown state is
    dropped (no update from an unknown state).
    """
    n = len(states)
    if not (len(actions) == len(keys) == len(dts) == n):
        raise LearningError("states, actions, keys and dts must have the same length")
    out: list[tuple[State, tuple[np.ndarray, np.ndarray], State, float]] = []
    k = 0
    while k < n - 1:
        s = states[k]
        if s is None:
            k += 1
            continue
        elapsed = float(dts[k])
        e = k + 1
        if mode == "smdp":
            while e < n - 1:
                se = states[e]
                if se is None or se.key != s.key or elapsed >= max_step_s - 1e-9:
                    break
                if max(abs(a - b) for a, b in zip(keys[e], keys[k], strict=True)) > action_tol:
                    break
                elapsed += float(dts[e])
                e += 1
        s2 = states[e]
        if s2 is not None:
            out.append((s, actions[k], s2, elapsed))
        k = e
    return Transitions.from_list(out)


@dataclass(frozen=True)
class FeatureFrame:
    """One control step of the bottom layer's input.

    ``views``: camera name -> goal centroid (u, v) normalised to [0, 1] (u right, v
    down), or None when that camera does not see the goal. ``torques``: the normalised
    (left, right) wheel torques in [-1, 1] applied after this frame, for ``dt`` seconds.
    """

    views: dict[str, tuple[float, float] | None]
    torques: tuple[float, float]
    dt: float


def frames_to_transitions(
    frames: Iterable[FeatureFrame],
    *,
    cameras: Iterable[str] = ("wide", "omni"),
    grid_n: int = 9,
    omni: PolarGrid | None = None,
    area: RangeGrid | None = None,
    mode: str = "smdp",
    max_step_s: float = 3.0,
    action_tol: float = 1e-6,
) -> Transitions:
    """The bottom layer's transitions from a per-frame stream (peer and offline alike)."""
    cams = tuple(cameras)
    states, actions, keys, dts = [], [], [], []
    for f in frames:
        tl, tr = (float(f.torques[0]), float(f.torques[1]))
        if not (-1.0 - 1e-9 <= tl <= 1.0 + 1e-9 and -1.0 - 1e-9 <= tr <= 1.0 + 1e-9):
            raise LearningError(f"normalised torques must lie in [-1, 1], got {f.torques!r}")
        if not (f.dt >= 0):
            raise LearningError(f"frame duration must be >= 0 s, got {f.dt!r}")
        states.append(bottom_state(f.views, cams, grid_n, omni, area))
        actions.append(torque_weights(tl, tr))
        keys.append((tl, tr))
        dts.append(float(f.dt))
    return cut(states, actions, keys, dts, mode=mode, max_step_s=max_step_s, action_tol=action_tol)


def bottom_transitions(frames: Iterable[FeatureFrame], bottom: BottomConfig) -> Transitions:
    """:func:`frames_to_transitions` with the bottom layer's own settings: the one cut
    the learner peer, ``strata train --log`` and the evaluation tools all use, so the
    same frames always give the same transitions."""
    return frames_to_transitions(
        frames,
        cameras=bottom.cameras,
        grid_n=bottom.grid_n,
        omni=bottom.polar(),
        area=bottom.area(),
        mode=bottom.cut,
        max_step_s=bottom.max_step_s,
        action_tol=bottom.action_tol,
    )
