"""The sweep file, one TOML checked by the one coercer (:mod:`hal.coerce`).

::

    [sweep]
    name = "small"
    seeds = [0, 1]            # training seeds
    max_passes = 2            # self-distribution passes per layer
    base_config = ""          # a strata TOML merged over the defaults (relative to this file)

    [budgets]                 # name = robot seconds of exploration for layer 0, 1, 2, ...
    small = [240, 180, 120]   # (the last value repeats upward, as a demo budget)

    [settings.default]        # name = [learning] settings over the demo's (empty: the demo's)
    [settings.gamma06]
    bottom_layer = { gamma = 0.6 }

    [episodes]
    seed = 0                  # the starts' seed: the same starts for every training
    starts = 5                # far, facing-away starts per (training, target, strategy)
    max_s = 60.0              # robot seconds per episode
    min_distance_m = 5.0
    targets = ["front", "near", "left"]
    strategies = ["layered", "bottom", "flat"]

An unknown key, a wrong type or a value out of range is one line naming the dotted
key (``sweep.seedz``, ``settings.gamma06.bottom_layer.gama``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hal.coerce import Section, deep_merge, setting
from hal.errors import ConfigError
from hal.tomlconfig import read_toml


def _unique(v: tuple[Any, ...]) -> str | None:
    return None if len(set(v)) == len(v) else "a list without repeats"


@dataclass
class SweepSection(Section):
    WHERE = "sweep"

    name: str = "sweep"
    seeds: tuple[int, ...] = setting((0,), ge=0, check=_unique)
    max_passes: int = setting(3, ge=1, le=20)
    base_config: str = ""


@dataclass
class EpisodesSection(Section):
    WHERE = "episodes"

    seed: int = setting(0, ge=0)
    starts: int = setting(5, ge=1, le=10_000)
    max_s: float = setting(60.0, gt=0, le=3600)
    min_distance_m: float = setting(5.0, ge=0)
    tol: float = setting(1.0 / 16, gt=0, le=1)
    targets: tuple[str, ...] = setting(("front",), check=_unique)
    strategies: tuple[str, ...] = setting(
        ("layered", "bottom", "flat"), choices=("layered", "bottom", "flat"), check=_unique
    )


def _budgets(v: dict[str, tuple[float, ...]]) -> str | None:
    if not v:
        return "a table of at least one budget (name = [seconds of layer 0, layer 1, ...])"
    for xs in v.values():
        if not xs or xs[0] <= 0 or min(xs) < 0:
            return "lists of robot seconds per layer, layer 0's > 0 and none < 0"
    return None


def _settings(v: dict[str, dict[str, Any]]) -> str | None:
    return None if v else "a table of at least one [settings.NAME] (may be empty)"


@dataclass
class SweepConfig(Section):
    sweep: SweepSection = setting(default_factory=SweepSection)
    budgets: dict[str, tuple[float, ...]] = setting(default_factory=dict, check=_budgets)
    settings: dict[str, dict[str, Any]] = setting(default_factory=dict, check=_settings)
    episodes: EpisodesSection = setting(default_factory=EpisodesSection)

    def check(self, where: str) -> None:
        from controller.learning import LearningConfig
        from controller.task import target_label, target_offsets

        for name, over in self.settings.items():
            LearningConfig.from_dict(learning_table(over), where=f"settings.{name}")
        for t in self.episodes.targets:
            try:
                target_offsets(t)
            except ConfigError as exc:
                raise ConfigError(f"episodes.targets: {exc}") from None
        labels = [target_label(t) for t in self.episodes.targets]
        if len(set(labels)) != len(labels):
            raise ConfigError("episodes.targets: a target name is used twice")


def learning_table(over: Mapping[str, Any]) -> dict[str, Any]:
    """A setting's ``[learning]`` table: ``over`` on the library's defaults, which are
    the settings the demo runs with (docs/demo.md)."""
    return deep_merge({}, over)


def load_sweep(path: str | Path) -> tuple[SweepConfig, Path | None]:
    """The checked sweep config and the base strata config file it names (or None)."""
    p = Path(path)
    sc = SweepConfig.from_dict(read_toml(p, "sweep config"), where="")
    base = None
    if sc.sweep.base_config:
        base = (p.parent / sc.sweep.base_config).resolve()
        if not base.is_file():
            raise ConfigError(f"sweep.base_config: no such file {base}")
    return sc, base
