"""Save and load a whole hierarchy: one ``.npz`` file with a JSON header.

The header holds the format name, its version, the config and each layer's shape;
the arrays hold every layer's Q, goals, ids, update counts and stored transitions.
Saving writes a temporary file beside the target, flushes it to disk and renames it
over the target, so a crash during save leaves the previous file intact. Loading
checks everything and raises :class:`HierarchyFileError` (a ConfigError) with a
message that says what is wrong.
"""

from __future__ import annotations

import json
import logging
import os
import re
import socket
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from controller.learning.config import LearningConfig
from controller.learning.errors import HierarchyFileError, LearningConfigError
from controller.learning.hierarchy import Hierarchy
from controller.learning.layer import Layer
from controller.learning.transitions import Transitions

log = logging.getLogger(__name__)

FORMAT = "strata-hierarchy"
VERSION = 1


def save(h: Hierarchy, path: str | Path) -> Path:
    """Write ``h`` to ``path`` atomically; returns the path."""
    p = Path(path)
    header: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "config": h.cfg.to_dict(),
        "n_bottom_states": h.n_bottom_states,
        "n_bottom_actions": h.n_bottom_actions,
        "layers": [
            {
                "level": L.level,
                "n_states": L.n_states,
                "n_actions": L.n_actions,
                "n_modules": L.n_modules,
                "next_id": L.next_id,
            }
            for L in h.layers
        ],
    }
    arrays: dict[str, np.ndarray] = {"header": np.array(json.dumps(header))}
    for k, L in enumerate(h.layers):
        arrays[f"L{k}_Q"] = L.Q
        arrays[f"L{k}_goals"] = L.goals
        arrays[f"L{k}_ids"] = L.ids
        arrays[f"L{k}_n_updates"] = L.n_updates
        if k < len(h.data):
            for f in Transitions.FIELDS:
                arrays[f"L{k}_tr_{f}"] = getattr(h.data[k], f)
    # host and pid in the name: a later save removes what a killed one left (_remove_stale)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{p.name}.{_owner()}.", suffix=".tmp", dir=p.parent if str(p.parent) else "."
    )
    try:
        with os.fdopen(fd, "wb") as fh:
            # numpy's stub cannot tell these keys from savez's allow_pickle keyword
            np.savez(fh, **arrays)  # type: ignore[arg-type]
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _remove_stale(p)
    log.info("saved hierarchy (%d layers) to %s", len(h.layers), p)
    return p


def _owner(pid: int | None = None) -> str:
    return f"{socket.gethostname()}-{os.getpid() if pid is None else pid}"


def _remove_stale(p: Path) -> None:
    """Delete the temporary files of saves to ``p`` whose process, on this host, is gone
    (killed mid-save). Best effort: a failure here never fails the save that just ended."""
    pat = re.compile(
        rf"\.{re.escape(p.name)}\.{re.escape(socket.gethostname())}-(\d+)\.[A-Za-z0-9_]+\.tmp"
    )
    try:
        for tmp in (p.parent if str(p.parent) else Path(".")).iterdir():
            m = pat.fullmatch(tmp.name)
            if m is None or int(m[1]) == os.getpid():
                continue
            try:
                os.kill(int(m[1]), 0)
            except ProcessLookupError:
                tmp.unlink(missing_ok=True)
                log.info("removed %s, left by a save that did not finish", tmp)
            except (OSError, OverflowError):  # alive (another user's) or not a pid: leave it
                pass
    except OSError as exc:
        log.warning("could not clean up after killed saves beside %s: %s", p, exc)


def load(path: str | Path) -> Hierarchy:
    """Read a hierarchy written by :func:`save`, validating it."""
    p = Path(path)
    if not p.is_file():
        raise HierarchyFileError(f"hierarchy file not found: {p}")
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError) as exc:
        raise HierarchyFileError(
            f"{p} is not a readable hierarchy file (truncated or foreign?): {exc}"
        ) from None
    if "header" not in arrays:
        raise HierarchyFileError(f"{p} has no header: not a {FORMAT} file")
    try:
        header = json.loads(str(arrays["header"]))
    except json.JSONDecodeError as exc:
        raise HierarchyFileError(f"{p}: header is not JSON: {exc}") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise HierarchyFileError(
            f"{p} is not a {FORMAT} file (format {header.get('format') if isinstance(header, dict) else None!r})"
        )
    if header.get("version") != VERSION:
        raise HierarchyFileError(
            f"{p}: format version {header.get('version')!r}, this code reads {VERSION}"
        )
    try:
        cfg = LearningConfig.from_dict(header["config"])
    except LearningConfigError as exc:
        raise HierarchyFileError(f"{p}: stored config is invalid: {exc}") from None
    h = Hierarchy(cfg, header["n_bottom_states"], header["n_bottom_actions"])
    for k, meta in enumerate(header["layers"]):
        try:
            L = Layer(meta["n_states"], meta["n_actions"], cfg.layer(k), k)
            Q, goals = arrays[f"L{k}_Q"], arrays[f"L{k}_goals"]
            ids, nu = arrays[f"L{k}_ids"], arrays[f"L{k}_n_updates"]
        except KeyError as exc:
            raise HierarchyFileError(f"{p}: layer {k} is incomplete (missing {exc})") from None
        M = meta["n_modules"]
        if (
            Q.shape != (M, L.n_states, L.n_actions)
            or goals.shape != (M,)
            or ids.shape != (M,)
            or nu.shape != (M,)
        ):
            raise HierarchyFileError(
                f"{p}: layer {k} arrays do not match its header "
                f"(Q {Q.shape}, expected {(M, L.n_states, L.n_actions)})"
            )
        if M and (goals.min() < 0 or goals.max() >= L.n_states):
            raise HierarchyFileError(f"{p}: layer {k} has a goal outside its {L.n_states} states")
        if k > 0 and L.n_states != h.layers[k - 1].n_modules:
            raise HierarchyFileError(
                f"{p}: layer {k} has {L.n_states} states but layer {k - 1} "
                f"holds {h.layers[k - 1].n_modules} modules"
            )
        L.Q, L.goals, L.ids, L.n_updates = (
            Q.astype(float),
            goals.astype(np.int64),
            ids.astype(np.int64),
            nu.astype(np.int64),
        )
        L.next_id = int(meta["next_id"])
        h.layers.append(L)
        if f"L{k}_tr_dt" in arrays:
            try:
                h.data.append(Transitions(*(arrays[f"L{k}_tr_{f}"] for f in Transitions.FIELDS)))
            except KeyError as exc:
                raise HierarchyFileError(
                    f"{p}: layer {k} transitions incomplete (missing {exc})"
                ) from None
    return h
