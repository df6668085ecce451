"""Load, merge and validate the run configuration.

The defaults live in ``controller/strata.toml``; a user's TOML file is merged over
them key by key. The merged dict (and its seed) is what a run records.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hal.errors import ConfigError
from hal.tomlconfig import merge, read_toml

DEFAULTS_PATH = Path(__file__).with_name("strata.toml")

#: tables whose keys belong to a backend that validates them itself (camera models)
OPEN_TABLES = {"can.cameras.wide", "can.cameras.omni", "learning"}


def load_toml(path: str | Path) -> dict[str, Any]:
    return read_toml(path, "config file")


def load_config(
    path: str | Path | None = None,
    *,
    seed: int | None = None,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Defaults, then the user's file, then ``overrides``; ``seed`` wins over all."""
    cfg = load_toml(DEFAULTS_PATH)
    if path:
        cfg = merge(cfg, load_toml(path), open_tables=OPEN_TABLES)
    if overrides:
        cfg = merge(cfg, overrides, open_tables=OPEN_TABLES)
    if seed is not None:
        cfg["seed"] = int(seed)
    if not isinstance(cfg.get("seed"), int) or cfg["seed"] < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {cfg.get('seed')!r}")
    if cfg.get("learning"):  # validated by the learner's own config, here, once
        from controller.learning.config import LearningConfig

        LearningConfig.from_dict(dict(cfg["learning"]))
    rid = cfg["robot"]["id"]
    if not isinstance(rid, str) or not rid or any(c in rid for c in "/*$#?"):
        raise ConfigError(f"robot.id must be a non-empty name without / * $ # ?, got {rid!r}")
    return cfg


def set_path(cfg: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``a.b.c`` in ``cfg`` (the key must exist)."""
    keys = dotted.split(".")
    node = cfg
    for k in keys[:-1]:
        node = node[k]
    if keys[-1] not in node:
        raise ConfigError(f"unknown config key {dotted!r}")
    node[keys[-1]] = value


def learning_config(cfg: dict[str, Any], seed: int | None = None) -> Any:
    """The run's ``[learning]`` table as a ``LearningConfig``; its seed is the run's
    unless the table sets one (``seed`` here overrides both)."""
    from controller.learning.config import LearningConfig

    d = dict(cfg.get("learning") or {})
    d.setdefault("seed", int(cfg.get("seed", 0)))
    if seed is not None:
        d["seed"] = int(seed)
    return LearningConfig.from_dict(d)
