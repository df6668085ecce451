"""Settings of the layered learner: plain dataclasses, every number a setting.

Defaults follow ``/work/shared/ALGORITHM.md`` except where ``docs/learning.md``
records a measured better choice. ``LearningConfig.from_dict`` validates a (possibly
partial) nested dict, e.g. the ``[learning]`` table of a TOML file, and rejects
unknown keys with a message that says what is known.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from controller.learning.errors import LearningConfigError

LEARNERS = ("fitted", "online")
ONLINE_FORMS = ("averager", "eq4")
DISCOUNT_UNITS = ("second", "step")
CUTS = ("smdp", "frame")
V_FORMS = ("eq3", "node_max")


@dataclass
class LayerConfig:
    """How one layer learns and distributes its modules.

    ``gamma`` is the discount per second of robot time (``discount_per="second"``)
    or per SMDP step of this layer (``"step"``). Activations and thresholds are
    dimensionless in [0, 1].
    """

    gamma: float = 0.7
    discount_per: str = "second"
    learner: str = "fitted"  # fitted iteration over stored transitions (measured best)
    online_form: str = "averager"  # "eq4": the paper's eq. (4); "averager": per-entry form
    alpha: float = 0.1  # online step size
    # V(s') in the learning target: "eq3" (the paper's max Q) or "node_max"
    # (sum_i w_i max_j Q_ij: the same for a one-hot s', and a contraction, so the fitted
    # iteration always settles; as good in the measurements and several times faster)
    v_form: str = "node_max"
    online_batch: int = 1  # >1: targets of a mini-batch from the Q before it (throughput)
    fitted_max_iter: int = 200
    fitted_tol: float = 1e-4  # stop when no Q entry moves more than this in one sweep
    value_floor: float = 0.0  # targets below it count as 0: the module's horizon
    # self-distribution of goal states (paper 2.2.3)
    contribution_threshold: float = 0.1  # T of step (1)
    theta_add: float = 0.8  # "low" of step (5)
    theta_del: float = 0.95  # "high" of step (6)
    move_margin: float = 0.0  # move only if V at the new goal is lower by more than this
    min_updates: int = 50  # transitions a module must have learned from to be judged
    max_modules: int = 400
    initial_goal: int = -1  # -1: the first module is born where exploration starts

    def validate(self, where: str = "layer") -> None:
        _in(where, "gamma", self.gamma, 0.0, 1.0, lo_open=True, hi_open=True)
        _choice(where, "discount_per", self.discount_per, DISCOUNT_UNITS)
        _choice(where, "learner", self.learner, LEARNERS)
        _choice(where, "online_form", self.online_form, ONLINE_FORMS)
        _choice(where, "v_form", self.v_form, V_FORMS)
        _in(where, "alpha", self.alpha, 0.0, 1.0, lo_open=True)
        _pos_int(where, "online_batch", self.online_batch)
        _pos_int(where, "fitted_max_iter", self.fitted_max_iter)
        _in(where, "fitted_tol", self.fitted_tol, 0.0, 1.0, lo_open=True)
        _in(where, "value_floor", self.value_floor, 0.0, 1.0, hi_open=True)
        _in(where, "contribution_threshold", self.contribution_threshold, 0.0, 1.0, hi_open=True)
        _in(where, "theta_add", self.theta_add, 0.0, 1.0)
        _in(where, "theta_del", self.theta_del, 0.0, 1.0)
        _in(where, "move_margin", self.move_margin, 0.0, 1.0)
        _pos_int(where, "min_updates", self.min_updates, zero_ok=True)
        _pos_int(where, "max_modules", self.max_modules)
        if not isinstance(self.initial_goal, int) or self.initial_goal < -1:
            raise LearningConfigError(
                f"{where}.initial_goal must be an integer >= -1, got {self.initial_goal!r}"
            )


def _bottom_default() -> LayerConfig:
    return LayerConfig()


def _upper_default() -> LayerConfig:
    # An upper step lasts as long as a lower module runs; discounting per step keeps
    # the upper horizon in "number of lower modules chained", as the paper's layers do.
    return LayerConfig(gamma=0.7, discount_per="step", min_updates=20)


@dataclass
class BottomConfig:
    """The bottom layer's state and action grids and its SMDP cuts (ALGORITHM.md 1, 2, 8)."""

    grid_n: int = 9  # nodes per image axis: 9 x 9 per camera
    cameras: tuple[str, ...] = ("wide", "omni")
    torque_levels: int = 3  # representative torques per wheel: {-1, 0, 1}
    cut: str = "smdp"  # "smdp": cut where the nearest node changes; "frame": every frame
    max_step_s: float = 3.0  # an SMDP step lasts at most this long, s
    action_tol: float = 1e-6  # torques closer than this count as the same action

    def validate(self) -> None:
        if not isinstance(self.grid_n, int) or self.grid_n < 2:
            raise LearningConfigError(f"bottom.grid_n must be an integer >= 2, got {self.grid_n!r}")
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise LearningConfigError(
                f"bottom.cameras must be distinct names, got {self.cameras!r}"
            )
        if self.torque_levels != 3:
            raise LearningConfigError(
                f"bottom.torque_levels: only 3 ({{-1, 0, 1}}) is implemented, got {self.torque_levels!r}"
            )
        _choice("bottom", "cut", self.cut, CUTS)
        _in("bottom", "max_step_s", self.max_step_s, 0.0, 1e6, lo_open=True)
        _in("bottom", "action_tol", self.action_tol, 0.0, 1.0)


@dataclass
class UpperConfig:
    """How upper-layer states are formed and how exploration steps end (ALGORITHM.md 5)."""

    # keep this many strongest lower activations, then renormalise; 1 (the most active
    # lower module) measured best: blended states made the upper greedy policy oscillate
    top_k: int = 1
    activation_floor: float = 1e-3  # lower activations below this are dropped
    stall_s: float = 3.0  # a step ends when the activation has not risen for this long, s
    step_max_s: float = 30.0  # ... or after this long, s
    max_layers: int = 6
    # activate only lower modules whose activation here is at least this (those that
    # can reach their goal from here), so that an upper step is a move between
    # neighbouring lower goals; none qualifies: any with g > 0; none: any
    explore_min_g: float = 0.3
    # after each exploration step, random motion for a random time up to this long, s,
    # so that steps start anywhere (not only at the goal the last one reached); 0: never
    interlude_max_s: float = 3.0

    def validate(self) -> None:
        _pos_int("upper", "top_k", self.top_k)
        _in("upper", "activation_floor", self.activation_floor, 0.0, 1.0, hi_open=True)
        _in("upper", "stall_s", self.stall_s, 0.0, 1e6, lo_open=True)
        _in("upper", "step_max_s", self.step_max_s, 0.0, 1e6, lo_open=True)
        _pos_int("upper", "max_layers", self.max_layers)
        _in("upper", "explore_min_g", self.explore_min_g, 0.0, 1.0)
        _in("upper", "interlude_max_s", self.interlude_max_s, 0.0, 1e6)


@dataclass
class StrategyConfig:
    """The task strategy (paper 2.2.5)."""

    theta_q: float = 0.5  # a module "can" reach the target if its max Q here is at least this
    # ... and (True) only if the target is nearer its goal than we are (its g at the
    # target > its g here); False: the paper's test alone
    require_progress: bool = True

    def validate(self) -> None:
        _in("strategy", "theta_q", self.theta_q, 0.0, 1.0)


@dataclass
class LearningConfig:
    """Every setting of the learner, and its seed."""

    seed: int = 0
    bottom: BottomConfig = field(default_factory=BottomConfig)
    bottom_layer: LayerConfig = field(default_factory=_bottom_default)
    upper_layer: LayerConfig = field(default_factory=_upper_default)
    upper: UpperConfig = field(default_factory=UpperConfig)
    strategy: StrategyConfig = field(default_factory=StrategyConfig)

    def validate(self) -> LearningConfig:
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise LearningConfigError(f"seed must be a non-negative integer, got {self.seed!r}")
        self.bottom.validate()
        self.bottom_layer.validate("bottom_layer")
        self.upper_layer.validate("upper_layer")
        self.upper.validate()
        self.strategy.validate()
        return self

    def layer(self, level: int) -> LayerConfig:
        """The settings of layer ``level`` (0: bottom)."""
        return self.bottom_layer if level == 0 else self.upper_layer

    def to_dict(self) -> dict[str, Any]:
        return _to_plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> LearningConfig:
        """Build from a nested dict (missing keys keep their defaults), validated."""
        cfg = _fill(cls(), d or {}, "learning")
        return cfg.validate()


def _to_plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _to_plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_to_plain(v) for v in x]
    return x


def _fill(obj: Any, d: dict[str, Any], where: str) -> Any:
    """Set the keys of ``d`` on ``obj`` (a dataclass holding its defaults), checking types."""
    if not isinstance(d, dict):
        raise LearningConfigError(f"{where} must be a table, got {d!r}")
    fields = {f.name: f for f in dataclasses.fields(obj)}
    for key, value in d.items():
        if key not in fields:
            raise LearningConfigError(
                f"unknown setting {where}.{key}; known: {', '.join(sorted(fields))}"
            )
        current = getattr(obj, key)
        path = f"{where}.{key}"
        if dataclasses.is_dataclass(current):
            setattr(obj, key, _fill(current, value, path))
        else:
            setattr(obj, key, _coerce(current, value, path))
    return obj


def _coerce(current: Any, value: Any, path: str) -> Any:
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise LearningConfigError(f"{path} must be true or false, got {value!r}")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise LearningConfigError(f"{path} must be an integer, got {value!r}")
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise LearningConfigError(f"{path} must be a number, got {value!r}")
        return float(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            raise LearningConfigError(f"{path} must be a string, got {value!r}")
        return value
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise LearningConfigError(f"{path} must be a list of names, got {value!r}")
        return tuple(value)
    raise LearningConfigError(f"{path}: unsupported setting type")  # pragma: no cover


def _in(
    where: str,
    name: str,
    v: Any,
    lo: float,
    hi: float,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    ok = isinstance(v, (int, float)) and not isinstance(v, bool)
    if ok:
        ok = (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        lb = "(" if lo_open else "["
        hb = ")" if hi_open else "]"
        raise LearningConfigError(f"{where}.{name} must be in {lb}{lo}, {hi}{hb}, got {v!r}")


def _pos_int(where: str, name: str, v: Any, zero_ok: bool = False) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or v < (0 if zero_ok else 1):
        raise LearningConfigError(
            f"{where}.{name} must be an integer >= {0 if zero_ok else 1}, got {v!r}"
        )


def _choice(where: str, name: str, v: Any, choices: tuple[str, ...]) -> None:
    if v not in choices:
        raise LearningConfigError(f"{where}.{name} must be one of {', '.join(choices)}, got {v!r}")
