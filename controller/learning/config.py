"""Settings of the layered learner: dataclasses, every number a setting.

The defaults are the measured settings every figure of the README and docs/ comes
from: the bottom layer discounts 0.9 per SMDP step (not 0.7 per second: on the
simulator the per-second discount's greedy policy got worse with more motion, 0/12 far
starts from 60 min, against 12/12 per step; docs/evaluation.md "The bottom layer's
discount"), theta_add 0.85 with a move margin of 0.05, fitted iteration capped, and the
strategy's paper test alone (docs/demo.md). docs/learning.md gives every setting's
meaning and what the grid-world measurements found.

Checked by the one coercer (:mod:`hal.coerce`): ``LearningConfig.from_dict``
takes a (possibly partial) nested dict, e.g. the ``[learning]`` table of a TOML file,
and an unknown key, a wrong type or a value out of range is one line naming it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from controller.learning.contrib import (
    PolarGrid,
    RangeGrid,
    State,
    block_sizes,
    bottom_state,
    node_positions,
)
from controller.learning.errors import LearningConfigError
from hal.coerce import Section, setting

LEARNERS = ("fitted", "online")
ONLINE_FORMS = ("averager", "eq4")
DISCOUNT_UNITS = ("second", "step")
CUTS = ("smdp", "frame")
V_FORMS = ("eq3", "node_max")
GOAL_NODES = ("learned", "terminal")
OMNI_GRIDS = ("square", "polar")


def _increasing(v: tuple[float, ...]) -> str | None:
    ok = len(v) >= 2 and all(b > a for a, b in zip(v, v[1:], strict=False))
    return None if ok else "at least 2 increasing radii"


def _distinct(v: tuple[str, ...]) -> str | None:
    return None if v and len(set(v)) == len(v) else "distinct camera names"


@dataclass
class LayerConfig(Section):
    """How one layer learns and distributes its modules.

    ``gamma`` is the discount per second of robot time (``discount_per="second"``)
    or per SMDP step of this layer (``"step"``); ``gamma_per_s`` multiplies a discount
    per second of the step's duration onto it (1, the default: none), so that per step a
    long step costs more than a short one. Activations and thresholds are
    dimensionless in [0, 1]. The class defaults are a generic layer's (ALGORITHM.md's
    values, which the grid-world tests use); :class:`LearningConfig`'s two layers
    default to the measured settings below.
    """

    ERROR = LearningConfigError

    gamma: float = setting(0.7, gt=0.0, lt=1.0)
    discount_per: str = setting("second", choices=DISCOUNT_UNITS)
    gamma_per_s: float = setting(1.0, gt=0.0, le=1.0)  # times gamma_per_s ** dt
    # fitted iteration over stored transitions (measured best)
    learner: str = setting("fitted", choices=LEARNERS)
    # "eq4": the paper's eq. (4); "averager": per-entry form
    online_form: str = setting("averager", choices=ONLINE_FORMS)
    alpha: float = setting(0.1, gt=0.0, le=1.0)  # online step size
    # V(s') in the learning target: "eq3" (the paper's max Q) or "node_max"
    # (sum_i w_i max_j Q_ij: the same for a one-hot s', and a contraction, so the fitted
    # iteration always settles; as good in the measurements and several times faster)
    v_form: str = setting("node_max", choices=V_FORMS)
    # a module's own goal node: "learned" (its Q row fitted like any other, from the
    # transitions that start there) or "terminal" (the fit holds that row at 1, the
    # value of being at the goal, and eq. (2)'s blend leaves the node out, its weight
    # going to the state's other nodes: the goal step is terminal, so what the data
    # shows after it is no part of the module's task; docs/evaluation.md)
    goal_node: str = setting("learned", choices=GOAL_NODES)
    # >1: targets of a mini-batch from the Q before it (throughput)
    online_batch: int = setting(1, ge=1)
    fitted_max_iter: int = setting(200, ge=1)
    # stop when no Q entry moves more than this in one sweep
    fitted_tol: float = setting(1e-4, gt=0.0, le=1.0)
    value_floor: float = setting(0.0, ge=0.0, lt=1.0)  # targets below it count as 0
    # self-distribution of goal states (paper 2.2.3)
    contribution_threshold: float = setting(0.1, ge=0.0, lt=1.0)  # T of step (1)
    theta_add: float = setting(0.8, ge=0.0, le=1.0)  # "low" of step (5)
    theta_del: float = setting(0.95, ge=0.0, le=1.0)  # "high" of step (6)
    # move only if V at the new goal is lower by more than this
    move_margin: float = setting(0.0, ge=0.0, le=1.0)
    min_updates: int = setting(50, ge=0)  # transitions learned from before it is judged
    max_modules: int = setting(400, ge=1)
    initial_goal: int = setting(-1, ge=-1)  # -1: born where exploration starts

    def validate(self, where: str = "layer") -> None:
        """Check again (after attributes were set by hand)."""
        type(self).from_dict(self.to_dict(), where)


def _bottom_default() -> LayerConfig:
    # Measured on the simulator (docs/evaluation.md, docs/demo.md): 0.9 per SMDP step,
    # a higher theta_add and a move margin (without it every small goal move refits a
    # module), the fitted iteration capped (it settles well before 60 sweeps).
    return LayerConfig(
        gamma=0.9,
        discount_per="step",
        theta_add=0.85,
        fitted_max_iter=60,
        fitted_tol=1e-3,
        move_margin=0.05,
    )


def _upper_default() -> LayerConfig:
    # An upper step lasts as long as a lower module runs; discounting per step keeps
    # the upper horizon in "number of lower modules chained", as the paper's layers do.
    return LayerConfig(
        gamma=0.7, discount_per="step", min_updates=20, fitted_max_iter=100, fitted_tol=1e-3
    )


@dataclass
class BottomConfig(Section):
    """The bottom layer's state and action grids and its SMDP cuts (docs/learning.md)."""

    ERROR = LearningConfigError

    grid_n: int = setting(9, ge=2)  # nodes per image axis: 9 x 9 per camera
    cameras: tuple[str, ...] = setting(("wide", "omni"), check=_distinct)
    # representative torques per wheel: {-1, 0, 1}, the only set implemented
    torque_levels: int = setting(3, choices=(3,))
    # "smdp": cut where the nearest node changes; "frame": every frame
    cut: str = setting("smdp", choices=CUTS)
    max_step_s: float = setting(3.0, gt=0.0, le=1e6)  # an SMDP step lasts at most this, s
    action_tol: float = setting(1e-6, ge=0.0, le=1.0)  # torques this close: one action
    # the omni camera's nodes: "square" (grid_n x grid_n, as the wide camera's) or
    # "polar" (omni_sectors bearings x the omni_rings radii: contrib.PolarGrid), so
    # that far ranges straight ahead get distinct nodes (docs/evaluation.md, seed 23)
    omni_grid: str = setting("square", choices=OMNI_GRIDS)
    omni_sectors: int = setting(16, ge=3, le=360)
    # ring radii, normalised image units from the omni image's centre, increasing;
    # fitted to the goal's radius facing it: 0.25 (< 0.5 m), 0.32 (0.7 m), 0.36 (1.1 m),
    # 0.39 (1.6 m), 0.41 (2.1 m), 0.425 (2.7 m), 0.44 (3.5 m), 0.455 (5.5 m), 0.47 (> 7 m)
    omni_rings: tuple[float, ...] = setting(
        (0.25, 0.32, 0.36, 0.39, 0.41, 0.425, 0.44, 0.455, 0.47),
        ge=0.0,
        le=0.75,
        check=_increasing,
    )

    # a range block over the omni goal's apparent area (contrib.RangeGrid): 0 nodes,
    # none (the default); its area bounds, px, far and near (measured facing the goal:
    # 82 px at 7-8 m, 455 at 3 m, 3602 at 0.5 m)
    omni_range: int = setting(0, ge=0, le=64, check=lambda v: None if v != 1 else "0 or >= 2")
    omni_range_px: tuple[float, float] = setting(
        (70.0, 3600.0), gt=0.0, lengths=(2,), check=_increasing
    )

    # True: the range block's nearest node is one of the state's nodes, so an SMDP step
    # also ends where it changes (measured: 0 of 72, docs/evaluation.md); False: its
    # weights alone refine the state
    omni_range_cut: bool = False
    # True: no range block; every omni node is split into omni_range range cells (the
    # product of the omni node and the range node), so that a far and a near goal on
    # one omni node are different states and different goals (docs/evaluation.md,
    # "A range product"); omni_range_cut is then implied
    omni_range_product: bool = False

    def area(self) -> RangeGrid | None:
        """The range block (or product), or None (``omni_range = 0``)."""
        if not self.omni_range:
            if self.omni_range_product:
                raise LearningConfigError(
                    "learning.bottom.omni_range_product needs omni_range >= 2 range nodes"
                )
            return None
        return RangeGrid(
            self.omni_range,
            *self.omni_range_px,
            cut=self.omni_range_cut or self.omni_range_product,
            product=self.omni_range_product,
        )

    def polar(self) -> PolarGrid | None:
        """The omni camera's polar grid, or None for the square one."""
        if self.omni_grid != "polar":
            return None
        return PolarGrid(self.omni_sectors, tuple(self.omni_rings))

    @property
    def n_states(self) -> int:
        """How many bottom-layer states (every camera's block)."""
        return sum(block_sizes(self.cameras, self.grid_n, self.polar(), self.area()))

    def positions(self) -> list[tuple[str, float, float] | None]:
        """Each bottom state's (camera, u, v) on the image plane (:func:`node_positions`)."""
        return node_positions(self.cameras, self.grid_n, self.polar(), self.area())

    def state(self, views: Mapping[str, tuple[float, float] | None]) -> State | None:
        """:func:`bottom_state` with these settings: the one mapping every caller uses."""
        return bottom_state(views, self.cameras, self.grid_n, self.polar(), self.area())


@dataclass
class UpperConfig(Section):
    """How upper-layer states are formed and how exploration steps end (docs/learning.md)."""

    ERROR = LearningConfigError

    # keep this many strongest lower activations, then renormalise; 1 (the most active
    # lower module) measured best: blended states made the upper greedy policy oscillate
    top_k: int = setting(1, ge=1)
    activation_floor: float = setting(1e-3, ge=0.0, lt=1.0)  # weaker activations dropped
    # a step ends when the activation has not risen for this long, s
    stall_s: float = setting(3.0, gt=0.0, le=1e6)
    step_max_s: float = setting(30.0, gt=0.0, le=1e6)  # ... or after this long, s
    max_layers: int = setting(6, ge=1)
    # activate only lower modules whose activation here is at least this (those that
    # can reach their goal from here), so that an upper step is a move between
    # neighbouring lower goals; none qualifies: any with g > 0; none: any
    explore_min_g: float = setting(0.3, ge=0.0, le=1.0)
    # after each exploration step, random motion for a random time up to this long, s,
    # so that steps start anywhere (not only at the goal the last one reached); 0: never
    interlude_max_s: float = setting(3.0, ge=0.0, le=1e6)


@dataclass
class StrategyConfig(Section):
    """The task strategy (paper 2.2.5)."""

    ERROR = LearningConfigError

    # a module "can" reach the target if its max Q here is at least this
    theta_q: float = setting(0.5, ge=0.0, le=1.0)
    # True: ... and only if the target is nearer its goal than we are (its g at the
    # target > its g here). False (measured): the paper's test alone; with the progress
    # test a layer whose candidate sits at its goal ends the climb there (docs/demo.md)
    require_progress: bool = False
    # True: a target node no bottom module aims at gets a module fitted for it from the
    # stored bottom transitions when the task starts (the paper's closing paragraph:
    # new behaviours learned from stored experience), and it finishes the approach
    # once the robot is at another of the target's nodes (docs/evaluation.md)
    fit_missing: bool = False


@dataclass
class LearningConfig(Section):
    """Every setting of the learner, and its seed."""

    WHERE = "learning"
    ERROR = LearningConfigError

    seed: int = setting(0, ge=0)
    bottom: BottomConfig = setting(default_factory=BottomConfig)
    bottom_layer: LayerConfig = setting(default_factory=_bottom_default)
    upper_layer: LayerConfig = setting(default_factory=_upper_default)
    upper: UpperConfig = setting(default_factory=UpperConfig)
    strategy: StrategyConfig = setting(default_factory=StrategyConfig)

    def validate(self) -> LearningConfig:
        """Check again (after attributes were set by hand); returns ``self``."""
        LearningConfig.from_dict(self.to_dict())
        return self

    def layer(self, level: int) -> LayerConfig:
        """The settings of layer ``level`` (0: bottom)."""
        return self.bottom_layer if level == 0 else self.upper_layer

    @classmethod
    def from_dict(cls, d: Any, where: str | None = None) -> LearningConfig:
        """Build from a nested dict (missing keys keep their defaults), checked."""
        return super().from_dict(d, where)
