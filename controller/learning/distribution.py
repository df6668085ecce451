"""Self-distribution of goal states (paper 2.2.3, steps 1-7), one step at the current state.

Each call may add, move or delete one module and returns what it did as a plain
:class:`ModuleEvent` (with the numbers that made it fire), or None. The caller
(re)trains an added or moved module from the stored transitions.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from controller.learning.contrib import State, member
from controller.learning.layer import Layer

log = logging.getLogger(__name__)


@dataclass
class ModuleEvent:
    """One change of a layer's modules, and why.

    ``kind``: "add", "move" or "delete". ``neighbors``: the representative states of
    S_neighbor (contribution > T) at the state where it fired, with ``v_noquery`` the
    largest goal activation of the other modules at each; ``value`` is the number
    compared with ``threshold`` (max for add, min for delete, V at the new goal for move).
    """

    kind: str
    layer: int
    module_id: int
    goal: int
    old_goal: int
    state_idx: list[int]
    state_w: list[float]
    neighbors: list[int]
    v_noquery: list[float]
    value: float
    threshold: float
    n_modules: int  # after the change
    reason: str
    step: int = -1  # the caller's counter (transition index, control step)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def distribute(
    layer: Layer, s: State, step: int = -1, G: np.ndarray | None = None
) -> ModuleEvent | None:
    """Steps (1)-(7) at state ``s``; applies the change to ``layer`` and returns it.

    A layer with an immature module (fewer than ``min_updates`` transitions learned)
    makes no change: its activations are not yet a distance, and judging by them would
    add a storm of modules around a newborn whose Q is still 0. ``G`` is the layer's
    ``rep_activations()`` if the caller has it at hand.
    """
    cfg = layer.cfg
    if layer.n_modules and int(layer.n_updates.min()) < cfg.min_updates:
        return None
    keep = (s.w > cfg.contribution_threshold) & (s.idx < layer.n_goal_states)  # (1)
    if not keep.any():  # (2)
        return None
    nb = np.unique(s.idx[keep])
    # (3): module_query has its goal in S_neighbor; with several, the one whose goal weighs most
    w_at = {int(i): float(s.w[s.idx == i].sum()) for i in nb}
    in_nb = np.flatnonzero(member(layer.goals, nb))
    query = -1
    if in_nb.size:
        query = int(max(in_nb, key=lambda m: (w_at[int(layer.goals[m])], -m)))
    # (4)
    if G is None:
        G = layer.rep_activations()
    others = np.ones(layer.n_modules, dtype=bool)
    if query >= 0:
        others[query] = False
    v = G[others][:, nb].max(axis=0) if others.any() else np.zeros(nb.size)
    common: dict[str, Any] = dict(
        layer=layer.level,
        state_idx=[int(i) for i in s.idx],
        state_w=[float(x) for x in s.w],
        neighbors=[int(i) for i in nb],
        v_noquery=[float(x) for x in v],
        step=step,
    )
    i_min = int(np.argmin(v))  # first minimum: ties go to the lower state index
    s_min = int(nb[i_min])
    if query < 0:
        vmax = float(v.max())
        if vmax < cfg.theta_add and layer.n_modules < cfg.max_modules:  # (5)
            mid = layer.add_module(s_min)
            return ModuleEvent(
                "add",
                module_id=mid,
                goal=s_min,
                old_goal=-1,
                value=vmax,
                threshold=cfg.theta_add,
                n_modules=layer.n_modules,
                reason=f"no module's goal near here and the others' best activation "
                f"{vmax:.3f} < theta_add {cfg.theta_add}",
                **common,
            )
        return None
    qid, qgoal = int(layer.ids[query]), int(layer.goals[query])
    vmin = float(v.min())
    if vmin > cfg.theta_del and layer.n_modules > 1:  # (6)
        layer.delete_module(query)
        return ModuleEvent(
            "delete",
            module_id=qid,
            goal=-1,
            old_goal=qgoal,
            value=vmin,
            threshold=cfg.theta_del,
            n_modules=layer.n_modules,
            reason=f"the others' weakest activation here {vmin:.3f} > theta_del "
            f"{cfg.theta_del}: this module is redundant",
            **common,
        )
    v_goal = float(v[int(np.flatnonzero(nb == qgoal)[0])])
    if s_min != qgoal and v[i_min] < v_goal - cfg.move_margin:  # (7)
        layer.move_module(query, s_min)
        return ModuleEvent(
            "move",
            module_id=qid,
            goal=s_min,
            old_goal=qgoal,
            value=float(v[i_min]),
            threshold=v_goal - cfg.move_margin,
            n_modules=layer.n_modules,
            reason=f"the others cover state {s_min} least ({v[i_min]:.3f} < "
            f"{v_goal:.3f} at the goal {qgoal} - margin {cfg.move_margin})",
            **common,
        )
    return None
