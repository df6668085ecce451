"""The run configuration: one tree of dataclasses, loaded and checked once.

The defaults live in ``controller/strata.toml`` (equal to the dataclasses' defaults, a
test checks); a user's TOML file is merged over them key by key, then ``overrides``,
then ``seed``; the one coercer (:mod:`hal.coerce`) builds :class:`StrataConfig` and
rejects an unknown key, a wrong type or a value out of range with one line naming the
dotted key. ``cfg.to_dict()`` is what a run records (the merged TOML content, every
key); :meth:`StrataConfig.from_dict` builds it back from that.

The tables: ``robot``, ``bus``, ``vision`` and ``explorer`` here; ``hal`` (and
``hal.drive``) in :mod:`hal.config`; ``can`` in :mod:`hal.can.config`; ``sim`` (and the
world file) in :mod:`sim_backend.config`; ``learning`` in
:mod:`controller.learning.config`; ``task`` in :mod:`controller.task`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.learning.config import LearningConfig
from controller.task import TaskConfig
from hal.can.config import CanConfig
from hal.coerce import Section, deep_merge, setting, to_plain
from hal.config import HalConfig
from hal.errors import ConfigError
from hal.overrides import parse_overrides as _parse_overrides
from hal.tomlconfig import read_toml
from sim_backend.config import SimConfig

__all__ = [
    "DEFAULTS_PATH",
    "BusConfig",
    "ConfigError",
    "ExplorerConfig",
    "RobotConfig",
    "StrataConfig",
    "VisionConfig",
    "learning_config",
    "load_config",
    "load_toml",
    "merge_config",
    "parse_overrides",
    "set_path",
    "to_plain",
]

DEFAULTS_PATH = Path(__file__).with_name("strata.toml")

HSV = tuple[int, int, int]


def robot_id_problem(rid: str) -> str | None:
    """None if ``rid`` can be a robot id (a key expression's second chunk), else what one is."""
    ok = rid and not any(c in rid for c in "/*$#?")
    return None if ok else "a non-empty name without / * $ # ?"


def _hsv(v: tuple[int, int, int]) -> str | None:
    return None if v[0] <= 179 else "three integers, H in 0..179 and S, V in 0..255"


@dataclass
class RobotConfig(Section):
    """id: key expressions are strata/<id>/..., so several robots share a bus."""

    WHERE = "robot"

    id: str = setting("r0", check=robot_id_problem)


@dataclass
class BusConfig(Section):
    """config_file: a Zenoh json5 file; empty: peer mode on tcp/127.0.0.1, no multicast."""

    WHERE = "bus"

    config_file: str = ""


@dataclass
class VisionConfig(Section):
    """HSV thresholds in OpenCV's ranges (H 0-179, S and V 0-255) and the smallest blob,
    px. The omni mirror circle is the camera's own (``[can.cameras.omni]``,
    :func:`controller.vision.circle.mirror_circles`), not a vision setting."""

    WHERE = "vision"

    goal_hsv_lo: HSV = setting((20, 120, 120), ge=0, le=255, check=_hsv)
    goal_hsv_hi: HSV = setting((35, 255, 255), ge=0, le=255, check=_hsv)
    ball_hsv_lo: HSV = setting((5, 150, 120), ge=0, le=255, check=_hsv)
    ball_hsv_hi: HSV = setting((18, 255, 255), ge=0, le=255, check=_hsv)
    min_area_px: int = setting(3, ge=0)


@dataclass
class ExplorerConfig(Section):
    """Random torques (``torques``: uniform in [-1, 1]^2, or ``grid``: one of the nine
    representative actions) are held for a random duration in [hold_min_s, hold_max_s], s.
    The bottom layer's directed pass (``refine``, :class:`~controller.learning.agents.BottomRefiner`)
    adds ``refine_bonus / sqrt(1 + n)`` to the Q of an action tried n times from the
    node and holds its choice for a uniform [hold_min_s, refine_hold_max_s] s."""

    WHERE = "explorer"

    hold_min_s: float = setting(0.3, gt=0)
    hold_max_s: float = setting(3.0, gt=0)
    torques: str = setting("uniform", choices=("uniform", "grid", "wander"))
    refine_bonus: float = setting(0.1, ge=0.0, le=100.0)
    refine_hold_max_s: float = setting(6.0, gt=0.0, le=1e6)

    def check(self, where: str) -> None:
        if self.hold_max_s < self.hold_min_s:
            raise ConfigError(
                f"{where}.hold_max_s must be >= {where}.hold_min_s ({self.hold_min_s}), "
                f"got {self.hold_max_s!r}"
            )
        if self.refine_hold_max_s < self.hold_min_s:
            raise ConfigError(
                f"{where}.refine_hold_max_s must be >= {where}.hold_min_s ({self.hold_min_s}), "
                f"got {self.refine_hold_max_s!r}"
            )


@dataclass
class StrataConfig(Section):
    """The whole run config. ``learning.seed`` is the run's ``seed`` unless the
    ``[learning]`` table sets one. ``cfg.to_dict()`` is its plain content (what a log
    records)."""

    seed: int = setting(0, ge=0)
    robot: RobotConfig = setting(default_factory=RobotConfig)
    bus: BusConfig = setting(default_factory=BusConfig)
    hal: HalConfig = setting(default_factory=HalConfig)
    sim: SimConfig = setting(default_factory=SimConfig)
    can: CanConfig = setting(default_factory=CanConfig)
    vision: VisionConfig = setting(default_factory=VisionConfig)
    explorer: ExplorerConfig = setting(default_factory=ExplorerConfig)
    learning: LearningConfig = setting(default_factory=LearningConfig)
    task: TaskConfig = setting(default_factory=TaskConfig)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, where: str | None = None) -> StrataConfig:
        """Built from a (possibly partial) nested dict, e.g. a recorded ``to_dict()``."""
        d = dict(d or {})
        seed, lt = d.get("seed", 0), d.get("learning")
        if isinstance(seed, int) and not isinstance(seed, bool):
            if lt is None:
                d["learning"] = {"seed": seed}
            elif isinstance(lt, Mapping) and "seed" not in lt:
                d["learning"] = {**lt, "seed": seed}
        return super().from_dict(d, "" if where is None else where)

    def merged(self, over: Mapping[str, Any]) -> StrataConfig:
        """A new config: ``over`` (a nested dict, e.g. from :func:`parse_overrides`)
        merged over this one key by key, checked. A new ``seed`` moves the learner's
        seed with it unless ``over`` sets that too or this config's differed."""
        d = self.to_dict()
        if "seed" in over and self.learning.seed == self.seed:
            lt = over.get("learning")
            if not (isinstance(lt, Mapping) and "seed" in lt):
                del d["learning"]["seed"]
        return StrataConfig.from_dict(deep_merge(d, over))


def load_toml(path: str | Path) -> dict[str, Any]:
    return read_toml(path, "config file")


def load_config(
    path: str | Path | None = None,
    *,
    seed: int | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> StrataConfig:
    """Defaults, then the user's file, then ``overrides`` (a nested dict); ``seed``
    wins over all. Raises :class:`ConfigError` (one line naming the key)."""
    cfg = load_toml(DEFAULTS_PATH)
    if path:
        cfg = deep_merge(cfg, load_toml(path))
    if overrides:
        cfg = deep_merge(cfg, overrides)
    if seed is not None:
        cfg["seed"] = seed
    return StrataConfig.from_dict(cfg)


def merge_config(cfg: StrataConfig, over: Mapping[str, Any]) -> StrataConfig:
    """``cfg.merged(over)``: the one merge of settings over a config."""
    return cfg.merged(over)


def parse_overrides(
    items: Iterable[str], root: type[Any] = StrataConfig, where: str | None = None
) -> dict[str, Any]:
    """``["hal.period_s=0.05", "learning.strategy.require_progress=true"]`` -> a nested
    dict for :func:`load_config`'s ``overrides`` or :func:`merge_config`, each value
    typed by its field below ``root`` (e.g. ``LearningConfig`` for keys relative to the
    ``[learning]`` table, ``LayerConfig`` with ``where="learning.bottom_layer"`` for a
    layer's) and checked: one line naming a bad key or value."""
    return _parse_overrides(items, root, getattr(root, "WHERE", "") if where is None else where)


def set_path(cfg: Section, dotted: str, value: Any) -> None:
    """Set ``a.b.c`` in ``cfg`` (the key must exist), checked like the file's value."""
    keys = dotted.split(".")
    node: Any = cfg
    for k in keys[:-1]:
        node = getattr(node, k, None)
        if not isinstance(node, Section):
            raise ConfigError(f"unknown config key {dotted!r}")
    if keys[-1] not in node.__dataclass_fields__:
        raise ConfigError(f"unknown config key {dotted!r}")
    setattr(node, keys[-1], value)


def learning_config(cfg: StrataConfig | Mapping[str, Any], seed: int | None = None) -> Any:
    """The run's ``[learning]`` table as a ``LearningConfig``; its seed is the run's
    unless the table sets one (``seed`` here overrides both). ``cfg`` may be the plain
    dict a log or ``--run-config`` holds."""
    if isinstance(cfg, StrataConfig):
        lc = cfg.learning
        return lc if seed is None else dataclasses.replace(lc, seed=int(seed))
    d = to_plain(cfg.get("learning") or {})
    d.setdefault("seed", int(cfg.get("seed", 0)))
    if seed is not None:
        d["seed"] = int(seed)
    return LearningConfig.from_dict(d)
