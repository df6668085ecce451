"""Save and load gathered transitions: one ``.npz`` with one array per field.

What an exploration phase hands to the next phase's build (``data0.npz`` of the
demo, ``--data-out`` / ``--build-data`` of the learner peer). The hierarchy itself is
saved by :mod:`controller.learning.store`; this is the raw experience beside it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from controller.learning.transitions import Transitions
from hal.errors import ConfigError


def save_transitions(
    tr: Transitions, path: str | Path, extra: dict[str, np.ndarray] | None = None
) -> Path:
    """Write ``tr`` to ``path`` via a temporary file and a rename (a crash leaves the
    previous file or none, never half of one); returns the path. ``extra``: arrays
    kept beside the fields (a pool of several robots' transitions: ``robot``, each
    transition's robot index), which :func:`load_transitions` does not read."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp.npz")
    arrays: dict[str, Any] = {f: getattr(tr, f) for f in Transitions.FIELDS} | (extra or {})
    np.savez(tmp, **arrays)
    tmp.replace(p)
    return p


def load_transitions(path: str | Path) -> Transitions:
    """The transitions in ``path``; a missing, unreadable or incomplete file is a
    :class:`~hal.errors.ConfigError` naming it."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            return Transitions(*(z[f] for f in Transitions.FIELDS))
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigError(f"cannot read transitions from {p}: {exc}") from None
