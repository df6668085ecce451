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
from pathlib import Path
from typing import Any

import numpy as np

from controller.learning._loadcheck import (
    check_integer,
    check_real,
    check_transitions,
    header_int,
    read_arrays,
)
from controller.learning.config import LearningConfig
from controller.learning.errors import (
    HierarchyFileError,
    HierarchyWriteError,
    LearningConfigError,
)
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
    if p.is_dir():
        raise HierarchyWriteError(f"cannot write hierarchy {p}: is a directory")
    if p.exists() and not p.is_file():
        # the rename below would replace it: /dev/null or /dev/full, for root
        raise HierarchyWriteError(f"cannot write hierarchy {p}: not a regular file")
    # host and pid in the name: a later save removes what a killed one left (_remove_stale)
    try:
        fd, tmp = tempfile.mkstemp(
            prefix=f".{p.name}.{_owner()}.", suffix=".tmp", dir=p.parent if str(p.parent) else "."
        )
    except OSError as exc:  # a missing or read-only folder: one line, not a traceback
        raise HierarchyWriteError(f"cannot write hierarchy {p}: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            # numpy's stub cannot tell these keys from savez's allow_pickle keyword
            np.savez(fh, **arrays)  # type: ignore[arg-type]
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except OSError as exc:  # a full disk, a folder replacing the target meanwhile
        Path(tmp).unlink(missing_ok=True)
        raise HierarchyWriteError(f"cannot write hierarchy {p}: {exc.strerror or exc}") from None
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
    """Read a hierarchy written by :func:`save`, validating it.

    A hostile or damaged file gets a :class:`HierarchyFileError` naming what is wrong,
    never another exception: each array's npy header is checked (dtype, shape, and that
    its declared size is the member's real size) before anything is allocated, the JSON
    header's fields have their types checked, and Q, weights and durations must be
    finite (:mod:`controller.learning._loadcheck`).
    """
    p = Path(path)
    if not p.is_file():
        raise HierarchyFileError(f"hierarchy file not found: {p}")
    arrays = read_arrays(p)
    if "header" not in arrays:
        raise HierarchyFileError(f"{p} has no header: not a {FORMAT} file")
    if arrays["header"].dtype.kind != "U" or arrays["header"].shape != ():
        raise HierarchyFileError(f"{p}: the header is not a string: not a {FORMAT} file")
    try:
        header = json.loads(str(arrays["header"]))
    except (json.JSONDecodeError, RecursionError) as exc:
        raise HierarchyFileError(f"{p}: header is not JSON: {exc}") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise HierarchyFileError(
            f"{p} is not a {FORMAT} file (format {header.get('format') if isinstance(header, dict) else None!r})"
        )
    if header.get("version") != VERSION:
        raise HierarchyFileError(
            f"{p}: format version {header.get('version')!r}, this code reads {VERSION}"
        )
    if not isinstance(header.get("config"), dict):
        raise HierarchyFileError(f"{p}: header field 'config' must be a table")
    try:
        cfg = LearningConfig.from_dict(header["config"])
    except LearningConfigError as exc:
        raise HierarchyFileError(f"{p}: stored config is invalid: {exc}") from None
    n_bottom_states = header_int(p, header, "n_bottom_states", 1)
    n_bottom_actions = header_int(p, header, "n_bottom_actions", 1)
    layers = header.get("layers")
    if not isinstance(layers, list) or not all(isinstance(m, dict) for m in layers):
        raise HierarchyFileError(f"{p}: header field 'layers' must be a list of tables")
    h = Hierarchy(cfg, n_bottom_states, n_bottom_actions)
    for k, meta in enumerate(layers):
        n_states = header_int(p, meta, "n_states", 1, f"layers[{k}].")
        n_actions = header_int(p, meta, "n_actions", 1, f"layers[{k}].")
        M = header_int(p, meta, "n_modules", 0, f"layers[{k}].")
        next_id = header_int(p, meta, "next_id", 0, f"layers[{k}].")
        L = Layer(n_states, n_actions, cfg.layer(k), k, h.n_bottom_goal_states if k == 0 else None)
        if L.cfg.max_modules < M:
            raise HierarchyFileError(
                f"{p}: layer {k} holds {M} modules, more than its max_modules={L.cfg.max_modules}"
            )
        try:
            Q, goals = arrays[f"L{k}_Q"], arrays[f"L{k}_goals"]
            ids, nu = arrays[f"L{k}_ids"], arrays[f"L{k}_n_updates"]
        except KeyError as exc:
            raise HierarchyFileError(f"{p}: layer {k} is incomplete (missing {exc})") from None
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
        check_real(p, f"L{k}_Q", Q)
        for name, a in ((f"L{k}_goals", goals), (f"L{k}_ids", ids), (f"L{k}_n_updates", nu)):
            check_integer(p, name, a)
        if M and (goals.min() < 0 or goals.max() >= L.n_states):
            raise HierarchyFileError(f"{p}: layer {k} has a goal outside its {L.n_states} states")
        if M and nu.min() < 0:
            raise HierarchyFileError(f"{p}: L{k}_n_updates has a negative count")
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
        L.next_id = next_id
        h.layers.append(L)
        if f"L{k}_tr_dt" in arrays:
            try:
                fields = [arrays[f"L{k}_tr_{f}"] for f in Transitions.FIELDS]
            except KeyError as exc:
                raise HierarchyFileError(
                    f"{p}: layer {k} transitions incomplete (missing {exc})"
                ) from None
            tr = dict(zip(Transitions.FIELDS, fields, strict=True))
            check_transitions(p, k, tr, L.n_states, L.n_actions)
            h.data.append(Transitions(*fields))
    return h
