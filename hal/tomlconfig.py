"""Reading TOML configuration and merging a user's file over the defaults.

Shared by the run configuration (``controller/config.py``) and the simulated world
(``sim_backend/config.py``): one key-by-key merge, one set of error messages.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

from hal.errors import ConfigError


def read_toml(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """Parse ``path``; a missing or malformed file is a :class:`ConfigError`."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{what} not found: {p}") from None
    except IsADirectoryError:
        raise ConfigError(f"{what} {p} is a directory") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} {p} is not valid TOML: {exc}") from None


def merge(
    base: Mapping[str, Any],
    over: Mapping[str, Any],
    *,
    what: str = "config",
    open_tables: Collection[str] = (),
    where: str = "",
) -> dict[str, Any]:
    """``over`` merged into a copy of ``base`` key by key. A key ``base`` does not
    have is an error naming it, except inside the dotted ``open_tables`` or any table
    within one (their keys a backend validates itself). Kept for callers of the dict
    config; :func:`hal.coerce.deep_merge` plus the coercer is the checked merge."""
    out: dict[str, Any] = dict(copy.deepcopy(base))
    is_open = any(where == t or where.startswith(t + ".") for t in open_tables)
    for key, value in over.items():
        path = f"{where}.{key}" if where else key
        if key not in base and not is_open:
            raise ConfigError(f"unknown {what} key {path!r}; known here: {', '.join(sorted(base))}")
        if isinstance(base.get(key), Mapping):
            if not isinstance(value, Mapping):
                raise ConfigError(f"{what} key {path!r} must be a table, got {value!r}")
            out[key] = merge(base[key], value, what=what, open_tables=open_tables, where=path)
        else:
            out[key] = value
    return out
