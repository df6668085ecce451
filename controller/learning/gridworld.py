"""Small worlds with known answers for the learner: a grid of cells, a corridor, a large grid.

Nodes sit at integer positions (x, y), 0 <= x < width, 0 <= y < height; node (x, y)
is representative state ``y*width + x``. The agent's position is continuous; its 9
actions mirror the bottom layer's 3 x 3 torque grid: action j moves by
``speed * dt * REP_TORQUES[j]`` cells along (x, y) per frame, clipped at the walls. With
``speed = dt = 1`` and a start on a node every frame moves exactly one cell (diagonals
included), so the number of steps from node a to node b is the Chebyshev distance and
a module with goal b has g(a) = gamma ** distance exactly. Smaller ``speed * dt`` gives
many frames per cell (the per-frame vs SMDP comparison). The state's contribution is
bilinear over the 4 surrounding nodes; ``blur`` spreads that share of it to the nearest
node's 4 neighbours (so that S_neighbor holds several states, as on the cameras' grid).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.learning.contrib import REP_TORQUES, State
from controller.learning.errors import LearningError
from controller.learning.transitions import Transitions, cut


@dataclass
class GridWorld:
    """A ``width x height`` grid world (height 1: a corridor). Units: cells, seconds."""

    width: int
    height: int = 1
    speed: float = 1.0  # cells per second along each axis
    dt: float = 1.0  # seconds per frame
    blur: float = 0.0

    def __post_init__(self) -> None:
        if self.width < 2 or self.height < 1:
            raise LearningError(
                f"grid world needs width >= 2 and height >= 1, got {self.width} x {self.height}"
            )
        if not (0.0 <= self.blur < 1.0) or self.speed <= 0 or self.dt <= 0:
            raise LearningError("grid world: blur in [0, 1), speed and dt > 0")
        self.pos = np.zeros(2)
        self.rng = np.random.default_rng(0)

    n_actions = len(REP_TORQUES)

    @property
    def n_states(self) -> int:
        return self.width * self.height

    def node(self, x: int, y: int = 0) -> int:
        return int(y) * self.width + int(x)

    def xy(self, i: int) -> tuple[int, int]:
        return int(i) % self.width, int(i) // self.width

    def distance(self, a: int, b: int) -> int:
        """Steps between nodes a and b at speed*dt = 1 (Chebyshev: diagonal moves)."""
        (ax, ay), (bx, by) = self.xy(a), self.xy(b)
        return max(abs(ax - bx), abs(ay - by))

    def state_of(self, pos: np.ndarray | tuple[float, float]) -> State:
        x, y = float(pos[0]), float(pos[1])
        wx = _axis(x, self.width)
        wy = _axis(y, self.height)
        acc: dict[int, float] = {}
        for ix, fx in wx:
            for iy, fy in wy:
                if fx * fy > 0:
                    acc[self.node(ix, iy)] = (
                        acc.get(self.node(ix, iy), 0.0) + (1 - self.blur) * fx * fy
                    )
        near = self.node(
            min(max(int(math.floor(x + 0.5)), 0), self.width - 1),
            min(max(int(math.floor(y + 0.5)), 0), self.height - 1),
        )
        if self.blur > 0:
            nx, ny = self.xy(near)
            nbrs = [
                (nx + dx, ny + dy)
                for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))
                if 0 <= nx + dx < self.width and 0 <= ny + dy < self.height
            ]
            for bx, by in nbrs:
                k = self.node(bx, by)
                acc[k] = acc.get(k, 0.0) + self.blur / len(nbrs)
        idx = np.array(sorted(acc), dtype=np.int64)
        w = np.array([acc[i] for i in idx])
        return State(idx, w / w.sum(), (near,))

    # ---- a Gymnasium-shaped interface ------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[State, dict[str, Any]]:
        """Start at ``options["node"]`` or ``options["pos"]``, else on a random node."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        options = options or {}
        if "pos" in options:
            self.pos = np.array(options["pos"], dtype=float)
        elif "node" in options:
            self.pos = np.array(self.xy(options["node"]), dtype=float)
        else:
            self.pos = np.array(
                [self.rng.integers(self.width), self.rng.integers(self.height)], dtype=float
            )
        return self.state_of(self.pos), {"pos": self.pos.copy()}

    def step(self, action: int | np.ndarray) -> tuple[State, float, bool, bool, dict[str, Any]]:
        """Move by action j (or the largest entry of a dense action contribution vector)."""
        j = int(np.argmax(action)) if np.ndim(action) else int(action)
        move = REP_TORQUES[j]
        if self.height == 1:
            move = np.array([move[0], 0.0])
        self.pos = np.clip(
            self.pos + self.speed * self.dt * move, 0, [self.width - 1, self.height - 1]
        )
        return self.state_of(self.pos), 0.0, False, False, {"pos": self.pos.copy()}

    # ---- experience --------------------------------------------------------------------
    def random_frames(
        self, n_frames: int, seed: int, hold: tuple[int, int] = (1, 1), start: int | None = None
    ) -> tuple[
        list[State], list[tuple[np.ndarray, np.ndarray]], list[tuple[float, ...]], list[float]
    ]:
        """Random motion: an action drawn uniformly, held for hold[0]..hold[1] frames."""
        rng = np.random.default_rng(seed)
        s, _ = self.reset(seed=seed, options=None if start is None else {"node": start})
        states: list[State] = []
        actions: list[tuple[np.ndarray, np.ndarray]] = []
        keys: list[tuple[float, ...]] = []
        dts: list[float] = []
        left, j = 0, 0
        for _ in range(n_frames):
            if left == 0:
                j = int(rng.integers(self.n_actions))
                left = int(rng.integers(hold[0], hold[1] + 1))
            states.append(s)
            actions.append((np.array([j]), np.array([1.0])))
            keys.append((float(j),))
            dts.append(self.dt)
            s, *_ = self.step(j)
            left -= 1
        states.append(s)
        actions.append((np.array([0]), np.array([1.0])))
        keys.append((-1.0,))
        dts.append(self.dt)
        return states, actions, keys, dts

    def random_transitions(
        self,
        n_frames: int,
        seed: int,
        hold: tuple[int, int] = (1, 1),
        mode: str = "smdp",
        max_step_s: float = 3.0,
    ) -> Transitions:
        """Transitions of ``n_frames`` of random motion, cut per frame or as SMDP steps."""
        st, ac, ke, dt = self.random_frames(n_frames, seed, hold)
        return cut(st, ac, ke, dt, mode=mode, max_step_s=max_step_s)

    def rollout(
        self,
        policy: Callable[[State], int | np.ndarray],
        start: int | tuple[float, float],
        goal_node: int,
        max_steps: int,
    ) -> tuple[bool, int]:
        """Run ``policy(state) -> action`` from ``start``; (reached goal_node's cell, steps)."""
        opts = {"node": start} if isinstance(start, (int, np.integer)) else {"pos": start}
        s, _ = self.reset(options=opts)
        for k in range(max_steps):
            if goal_node in s.at:
                return True, k
            s, *_ = self.step(policy(s))
        return goal_node in s.at, max_steps


def _axis(x: float, n: int) -> list[tuple[int, float]]:
    if n == 1:
        return [(0, 1.0)]
    x = min(max(x, 0.0), n - 1.0)
    k0 = min(int(math.floor(x)), n - 2)
    f = x - k0
    return [(k0, 1.0 - f), (k0 + 1, f)]
