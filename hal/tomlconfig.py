"""Reading a TOML configuration file, with one set of error messages.

Shared by the run configuration (``controller/config.py``) and the simulated world
(``sim_backend/config.py``); the one merge is :func:`hal.coerce.deep_merge`.
"""

from __future__ import annotations

import tomllib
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
