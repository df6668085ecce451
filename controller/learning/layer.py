"""A layer of learning modules as one array: Q[module, state, action] (paper 2.1, 2.2.1).

Every module of a layer shares the layer's representative states and actions and
differs only in its goal state. Reward 1 on the step that reaches the goal, and that
step is terminal for the module; the discount is ``gamma ** dt`` (dt in seconds, or 1
per step). We take the reward at the end of the step (target ``gamma**dt * (r + V)``), so
that the goal state activation is ``g ~ gamma ** (time to goal)`` and exactly
``gamma ** d`` in a world of unit steps at distance d.

Two learners, both for all modules at once:
- online: transition by transition, eq. (4) of the paper or the per-entry "averager"
  form ``Q_ij += alpha w_i w_j (target - Q_ij)``;
- fitted: over stored transitions, ``Q_ij`` = the contribution-weighted mean of the
  targets of the transitions touching it, repeated until it settles (a fitted value
  iteration with an averager, which is a max-norm contraction and converges).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from controller.learning.config import LayerConfig
from controller.learning.contrib import State, member
from controller.learning.errors import LearningError
from controller.learning.transitions import Transitions

log = logging.getLogger(__name__)


@dataclass
class FitReport:
    """What a fitted solution did: sweeps run, last largest change, whether it settled."""

    iterations: int
    max_change: float
    converged: bool
    n_transitions: int


def max_q_rows(Q: np.ndarray, idx: np.ndarray, w: np.ndarray, v_form: str = "eq3") -> np.ndarray:
    """Eq. (3) for one module's Q (S, A) at N states given as (N, K) indices and weights.

    a* = sum_k w_k e(argmax_j Q[idx_k, j]) (eq. 2), and max Q = sum_i sum_j w_i a*_j Q_ij
    = sum_k w_k (sum_i w_i Q[idx_i, :])[argmax_j Q[idx_k, j]]. ``v_form="node_max"``
    gives sum_i w_i max_j Q_ij instead (equal for a one-hot state; a contraction, so
    the fitted iteration always settles).
    """
    if v_form == "node_max":
        return cast(np.ndarray, (w * Q.max(axis=1)[idx]).sum(axis=1))
    pi = Q.argmax(axis=1)[idx]  # (N, K): greedy representative action at each node
    qrow = np.einsum("nk,nka->na", w, Q[idx])  # (N, A): eq. (1) for every action
    return cast(np.ndarray, (w * np.take_along_axis(qrow, pi, axis=1)).sum(axis=1))


class Layer:
    """The modules of one layer: ``Q`` (M, S, A), ``goals`` (M,), stable ``ids`` (M,).

    ``n_updates[m]`` counts the transitions module m has learned from (a module is
    judged by self-distribution only once it reaches ``cfg.min_updates``).
    """

    def __init__(
        self,
        n_states: int,
        n_actions: int,
        cfg: LayerConfig | None = None,
        level: int = 0,
        n_goal_states: int | None = None,
    ) -> None:
        if n_states < 1 or n_actions < 1:
            raise LearningError(f"a layer needs states and actions, got {n_states} x {n_actions}")
        self.n_states = int(n_states)
        #: states 0 .. n_goal_states - 1 may be a module's goal (the bottom layer's range
        #: block, after the cameras' blocks, refines the state and is no goal)
        self.n_goal_states = int(n_states if n_goal_states is None else n_goal_states)
        self.n_actions = int(n_actions)
        self.cfg = cfg or LayerConfig()
        self.level = int(level)
        self.Q = np.zeros((0, self.n_states, self.n_actions))
        self.goals = np.zeros(0, dtype=np.int64)
        self.ids = np.zeros(0, dtype=np.int64)
        self.n_updates = np.zeros(0, dtype=np.int64)
        self.next_id = 0

    # ---- modules -------------------------------------------------------------------
    @property
    def n_modules(self) -> int:
        return int(self.goals.shape[0])

    def add_module(self, goal: int) -> int:
        """A new module (Q = 0) with its goal at representative state ``goal``; returns its id."""
        self._check_state(goal)
        if self.n_modules >= self.cfg.max_modules:
            raise LearningError(
                f"layer {self.level} already holds max_modules={self.cfg.max_modules}"
            )
        self.Q = np.concatenate([self.Q, np.zeros((1, self.n_states, self.n_actions))])
        self.goals = np.append(self.goals, int(goal))
        mid = self.next_id
        self.ids = np.append(self.ids, mid)
        self.n_updates = np.append(self.n_updates, 0)
        self.next_id += 1
        return mid

    def delete_module(self, m: int) -> None:
        self.Q = np.delete(self.Q, m, axis=0)
        self.goals = np.delete(self.goals, m)
        self.ids = np.delete(self.ids, m)
        self.n_updates = np.delete(self.n_updates, m)

    def move_module(self, m: int, goal: int) -> None:
        """Move module m's goal; its Q no longer holds (it is reset and must be retrained)."""
        self._check_state(goal)
        self.goals[m] = int(goal)
        self.Q[m] = 0.0
        self.n_updates[m] = 0

    def index_of(self, module_id: int) -> int:
        hit = np.flatnonzero(self.ids == module_id)
        if hit.size == 0:
            raise LearningError(f"layer {self.level} has no module with id {module_id}")
        return int(hit[0])

    def _check_state(self, i: int) -> None:
        if not (0 <= int(i) < self.n_states):
            raise LearningError(
                f"state {i} out of range [0, {self.n_states}) in layer {self.level}"
            )

    def discount(self, dt: np.ndarray | float) -> np.ndarray:
        """gamma ** dt (per second) or gamma (per step), times gamma_per_s ** dt."""
        return cast(np.ndarray, self._discount(np.asarray(dt, dtype=float)))

    def _discount(self, dt: Any) -> Any:
        # float or array alike, so that the one-transition online update (the live path)
        # stays in Python floats; 1.0 ** dt is exactly 1, so gamma_per_s = 1 changes nothing
        c = self.cfg
        base = c.gamma if c.discount_per == "step" else c.gamma**dt
        return base * c.gamma_per_s**dt

    # ---- eqs. (1)-(3) ---------------------------------------------------------------
    def q_value(self, s: State, a_idx: np.ndarray, a_w: np.ndarray) -> np.ndarray:
        """Eq. (1) for every module: (M,)."""
        sub = self.Q[:, s.idx[:, None], np.asarray(a_idx)[None, :]]
        q: np.ndarray = np.einsum("mij,i,j->m", sub, s.w, np.asarray(a_w, dtype=float))
        return q

    def greedy(self, s: State, allowed: np.ndarray | None = None) -> np.ndarray:
        """Eq. (2) for every module: a* as dense (M, A) contribution vectors.

        ``allowed`` (A,) bool restricts the argmax to those representative actions.
        """
        Qg = self.Q[:, s.idx, :]
        if allowed is not None:
            Qg = np.where(np.asarray(allowed, dtype=bool)[None, None, :], Qg, -np.inf)
        pi = Qg.argmax(axis=2)  # (M, K)
        # A node whose Q row is flat (nothing learned there) has no preferred action: take
        # the middle one (zero torque at the bottom) rather than whichever comes first.
        flat = Qg.max(axis=2) == np.where(np.isfinite(Qg), Qg, np.inf).min(axis=2)
        if flat.any() and (allowed is None or allowed[self.n_actions // 2]):
            pi[flat] = self.n_actions // 2
        W = np.broadcast_to(s.w, (self.n_modules, len(s.idx)))
        if self.cfg.goal_node == "terminal":
            # the goal's own node has no action of the module's task: its weight goes to
            # the other nodes (unless it is the only one)
            own = self.goals[:, None] == s.idx[None, :]
            rest = np.where(own, 0.0, W)
            total = rest.sum(axis=1, keepdims=True)
            W = np.where(total > 0, rest / np.where(total > 0, total, 1.0), W)
        out = np.zeros((self.n_modules, self.n_actions))
        rows = np.repeat(np.arange(self.n_modules), len(s.idx))
        np.add.at(out, (rows, pi.ravel()), W.ravel())
        return out

    def max_q(self, s: State) -> np.ndarray:
        """Eq. (3) for every module: (M,)."""
        Qg = self.Q[:, s.idx, :]  # (M, K, A)
        qrow = np.einsum("k,mka->ma", s.w, Qg)
        pi = Qg.argmax(axis=2)
        v: np.ndarray = (s.w[None, :] * np.take_along_axis(qrow, pi, axis=1)).sum(axis=1)
        return v

    def activations(self, s: State) -> np.ndarray:
        """Goal state activation g = clip(max Q, 0, 1), and 1 at the module's goal: (M,)."""
        g: np.ndarray = np.clip(self.max_q(s), 0.0, 1.0)
        if s.at:
            g[member(self.goals, s.at)] = 1.0
        return g

    def rep_activations(self) -> np.ndarray:
        """g of every module at every representative state (one-hot states): (M, S)."""
        G: np.ndarray = np.clip(self.Q.max(axis=2), 0.0, 1.0)
        G[np.arange(self.n_modules), self.goals] = 1.0
        return G

    # ---- learning -------------------------------------------------------------------
    def _targets(self, Qm: np.ndarray, goals: np.ndarray, tr: Transitions) -> np.ndarray:
        """(m, N) targets gamma**dt * (r + (1 - done) V(s')) for modules with Q ``Qm``."""
        done = tr.reached(goals).T  # (m, N)
        disc = self.discount(tr.dt)
        V = np.empty((Qm.shape[0], len(tr)))
        for k in range(Qm.shape[0]):
            V[k] = max_q_rows(Qm[k], tr.s2_idx, tr.s2_w, self.cfg.v_form)
        T = cast(np.ndarray, disc[None, :] * np.where(done, 1.0, V))
        if self.cfg.value_floor > 0:
            T[self.cfg.value_floor > T] = 0.0
        return T

    def update_online(self, tr: Transitions) -> None:
        """Learn from transitions in order, all modules at once (eq. (4) or the averager).

        With ``online_batch`` = 1 each transition sees the Q left by the one before (the
        paper's online rule). With B > 1 the targets of B transitions come from the Q
        before them and their updates are summed (the averager's step per entry is
        capped at 1 so it never overshoots its targets' mean).
        """
        if self.n_modules == 0 or len(tr) == 0:
            return
        tr.check(self.n_states, self.n_actions)
        B = self.cfg.online_batch
        terminal = self.cfg.goal_node == "terminal"
        if terminal:
            own = (np.arange(self.n_modules), self.goals)
            self.Q[own] = 1.0
        if B == 1:
            for n in range(len(tr)):
                self._online_one(tr, n)
                if terminal:
                    self.Q[own] = 1.0
        else:
            for start in range(0, len(tr), B):
                self._online_batch(tr.subset(slice(start, start + B)))
                if terminal:
                    self.Q[own] = 1.0
        self.n_updates += len(tr)

    def _online_one(self, tr: Transitions, n: int) -> None:
        # one transition, all modules; written for few numpy calls (this is the live path)
        Q, alpha = self.Q, self.cfg.alpha
        sw, aw, s2w = tr.s_w[n], tr.a_w[n], tr.s2_w[n]
        si, ai, s2i = tr.s_idx[n][sw > 0], tr.a_idx[n][aw > 0], tr.s2_idx[n][s2w > 0]
        sw, aw, s2w = sw[sw > 0], aw[aw > 0], s2w[s2w > 0]
        Qg = Q[:, s2i, :]  # (M, K, A)
        if self.cfg.v_form == "node_max":
            v = Qg.max(axis=2) @ s2w
        else:  # eq. (3): sum_k w_k (sum_i w_i Q_i)[argmax_j Q_kj]
            qrow = s2w @ Qg  # (M, A)
            v = qrow[np.arange(Q.shape[0])[:, None], Qg.argmax(axis=2)] @ s2w
        at = tr.s2_at[n]
        done = (self.goals[:, None] == at[None, :]).any(axis=1)
        disc = float(self._discount(float(tr.dt[n])))
        t = disc * np.where(done, 1.0, v)
        if self.cfg.value_floor > 0:
            t[self.cfg.value_floor > t] = 0.0
        c = np.outer(sw, aw)
        ix = (slice(None), si[:, None], ai[None, :])
        sub = Q[ix]
        if self.cfg.online_form == "eq4":
            qsa = (sub * c).sum(axis=(1, 2))
            Q[ix] = sub + alpha * c * (t - qsa)[:, None, None]
        else:
            Q[ix] = sub + alpha * c * (t[:, None, None] - sub)

    def _online_batch(self, tr: Transitions) -> None:
        M, S, A = self.Q.shape
        N = len(tr)
        Qf = self.Q.reshape(M, S * A)
        # targets of the whole batch from the Q before it, all modules at once
        if self.cfg.v_form == "node_max":
            V = (tr.s2_w[None] * self.Q.max(axis=2)[:, tr.s2_idx]).sum(axis=2)
        else:
            pi = self.Q.argmax(axis=2)[:, tr.s2_idx]  # (M, N, K): greedy action at each node of s'
            # eq. (1) at s' for every action, as one product with the dense (N, S) weights
            keep = tr.s2_w > 0
            W2 = np.zeros((N, S))
            W2[np.nonzero(keep)[0], tr.s2_idx[keep]] = tr.s2_w[keep]
            qrow = (
                (W2 @ self.Q.transpose(1, 0, 2).reshape(S, M * A))
                .reshape(N, M, A)
                .transpose(1, 0, 2)
            )
            V = (tr.s2_w[None] * np.take_along_axis(qrow, pi, axis=2)).sum(axis=2)  # (M, N)
        T = self.discount(tr.dt)[None, :] * np.where(tr.reached(self.goals).T, 1.0, V)
        if self.cfg.value_floor > 0:
            T[self.cfg.value_floor > T] = 0.0
        # P[entry, n]: transition n's contribution to (state, action) entry; the entries of
        # one transition are distinct, so plain assignment fills it
        f, c, nrep = _pairs(tr, A)
        P = np.zeros((S * A, N))
        P[f, nrep] = c
        if self.cfg.online_form == "eq4":
            qs = Qf @ P  # (M, N): eq. (1) at every transition
            Qf += self.cfg.alpha * ((T - qs) @ P.T)
        else:
            D = P.sum(axis=1)
            hit = D > 0
            mean = (T @ P.T)[:, hit] / D[hit]
            step = np.minimum(self.cfg.alpha * D[hit], 1.0)
            Qf[:, hit] += step * (mean - Qf[:, hit])

    def fit(
        self,
        tr: Transitions,
        modules: np.ndarray | list[int] | None = None,
        *,
        warm: bool = False,
        keep: np.ndarray | None = None,
    ) -> FitReport:
        """Fitted solution over stored transitions for ``modules`` (default all), in place.

        Starts from Q = 0 (or the current Q with ``warm``); entries no transition touches
        stay 0 ("not experienced"). Stops when no entry moves more than ``fitted_tol``.
        ``keep`` (len(modules), N) bool: the transitions each module learns from (default
        all); the same as fitting each module on its own subset, in one iteration.
        """
        mods = np.arange(self.n_modules) if modules is None else np.asarray(modules, dtype=np.int64)
        if mods.size == 0 or len(tr) == 0:
            return FitReport(0, 0.0, True, len(tr))
        tr.check(self.n_states, self.n_actions)
        SA = self.n_states * self.n_actions
        f, c, nrep = _pairs(tr, self.n_actions)
        # per module: each (entry, transition) contribution and their sum per entry
        if keep is None:
            cm, D = [c] * mods.size, [np.bincount(f, c, minlength=SA)] * mods.size
        else:
            if np.shape(keep) != (mods.size, len(tr)):
                raise LearningError(f"keep must be {(mods.size, len(tr))}, got {np.shape(keep)}")
            cm = [c * np.asarray(keep, dtype=bool)[k, nrep] for k in range(mods.size)]
            D = [np.bincount(f, x, minlength=SA) for x in cm]
        hit = [d > 0 for d in D]
        Qm = self.Q[mods].copy() if warm else np.zeros((mods.size, self.n_states, self.n_actions))
        goals = self.goals[mods]
        change, it, converged = np.inf, 0, False
        terminal = self.cfg.goal_node == "terminal"
        A = self.n_actions
        if terminal:
            Qm[np.arange(mods.size), goals, :] = 1.0
        for it in range(1, self.cfg.fitted_max_iter + 1):  # noqa: B007 - reported below
            T = self._targets(Qm, goals, tr)
            new = np.zeros((mods.size, SA))
            for k in range(mods.size):
                new[k] = np.bincount(f, cm[k] * T[k, nrep], minlength=SA)
                new[k, hit[k]] /= D[k][hit[k]]
                if terminal:  # being at the goal is worth the reward, whatever follows
                    new[k, goals[k] * A : (goals[k] + 1) * A] = 1.0
            change = float(np.abs(new - Qm.reshape(mods.size, SA)).max())
            Qm = new.reshape(mods.size, self.n_states, self.n_actions)
            if change < self.cfg.fitted_tol:
                converged = True
                break
        if not converged:
            log.warning(
                "layer %d fit: %d sweeps, last change %.2g > tol %.2g",
                self.level,
                it,
                change,
                self.cfg.fitted_tol,
            )
        self.Q[mods] = Qm
        self.n_updates[mods] = len(tr)
        return FitReport(it, change, converged, len(tr))

    def learn(
        self, tr: Transitions, modules: np.ndarray | list[int] | None = None
    ) -> FitReport | None:
        """The configured learner: ``fitted`` (over ``tr``) or ``online`` (in order)."""
        if self.cfg.learner == "fitted":
            return self.fit(tr, modules)
        self.update_online(tr)
        return None

    def nbytes_per_module(self) -> int:
        """Bytes one module holds (its Q slice, goal, id, update count)."""
        return self.n_states * self.n_actions * self.Q.itemsize + 3 * 8


def _pairs(tr: Transitions, n_actions: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The non-zero (state, action) entries of every transition: flat index, weight, transition."""
    N = len(tr)
    f = (tr.s_idx[:, :, None] * n_actions + tr.a_idx[:, None, :]).reshape(N, -1)
    c = (tr.s_w[:, :, None] * tr.a_w[:, None, :]).reshape(N, -1)
    nrep = np.broadcast_to(np.arange(N)[:, None], f.shape)
    keep = c > 0
    return f[keep], c[keep], nrep[keep]
