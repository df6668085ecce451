"""Saved targets for the real robot: a target state read from the live vision with the
robot placed by hand at the target, kept by name in a targets file.

The file is the list of :class:`controller.task.Target` records that
:func:`controller.task.save_targets` writes and the learner's task mode reads
(``strata node learner --mode task --targets FILE --target NAME``), plus what the
recording measured (``recorded``: when, how many frames, the spread). Its default
place is :func:`default_targets_path`: ``$XDG_DATA_HOME/strata/targets-<robot>.json``
(``~/.local/share/strata/targets-r0.json``), one file per robot because a target is
what that robot's cameras see.

:func:`steady_target` judges a recording: the goal must be seen (by at least one
camera, in every frame), each camera must see it in every frame or in none, and each
centroid must stay within ``steady_tol`` (image fractions, max - min over the window).
The saved centroid is the median of the window.
"""

from __future__ import annotations

import json
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller.messages import CAMERAS
from controller.task import DEFAULT_TOL, Features, Target
from hal.errors import ConfigError, StrataError

__all__ = [
    "STEADY_TOL",
    "TargetError",
    "TargetStore",
    "check_name",
    "default_targets_path",
    "steady_target",
]

#: a recording's centroids may spread (max - min, image fractions) by this much: half
#: the task's reach tolerance, so the recorded state sits well inside what counts as there
STEADY_TOL = DEFAULT_TOL / 2
#: fewer vision frames than this in the window cannot show that the reading is steady
MIN_FRAMES = 5

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class TargetError(StrataError):
    """A recording that cannot be saved (no vision, goal not seen, not steady), or a
    targets file operation that cannot be done; the message is one line."""


def default_targets_path(robot: str) -> Path:
    """``$XDG_DATA_HOME/strata/targets-<robot>.json`` (default ``~/.local/share``)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "strata" / f"targets-{robot}.json"


def check_name(name: str) -> str:
    """A target name: letters, digits, ``_ . -``, up to 64, not starting with a sign."""
    if not _NAME.match(name):
        raise ConfigError(
            f"bad target name {name!r}: use letters, digits, '_', '.', '-' (up to 64, "
            "starting with a letter or digit)"
        )
    return name


@dataclass(frozen=True)
class Recording:
    """What :func:`steady_target` made of a window: the target and its figures."""

    target: Target
    frames: int
    spread: dict[str, float]  # camera -> max - min of u and v over the window (seen only)
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        d = self.target.to_dict()
        d["recorded"] = {
            "at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "frames": self.frames,
            "seconds": round(self.seconds, 3),
            "spread": {k: round(v, 5) for k, v in self.spread.items()},
        }
        return d


def steady_target(
    name: str,
    frames: list[Features],
    *,
    seconds: float,
    steady_tol: float = STEADY_TOL,
    pose: tuple[float, float, float] | None = None,
) -> Recording:
    """The target ``name`` from a window of vision readings, or a :class:`TargetError`
    saying why not (fewer than :data:`MIN_FRAMES` frames, goal not seen, a camera that
    sees it in some frames only, a centroid that moved more than ``steady_tol``)."""
    n = len(frames)
    if n < MIN_FRAMES:
        raise TargetError(
            f"only {n} vision frames in {seconds:g} s (need {MIN_FRAMES}): is the vision "
            "peer running at the control rate? (strata doctor)"
        )
    views = [f.views() for f in frames]
    seen = {cam: sum(1 for v in views if v[cam] is not None) for cam in CAMERAS}
    if not any(seen.values()):
        raise TargetError(
            f"goal not seen: no camera saw the goal in {n} frames over {seconds:g} s "
            "(is the goal in view and lit? strata log plot shows what vision sees)"
        )
    feats: dict[str, tuple[float, float] | None] = {}
    spread: dict[str, float] = {}
    for cam in CAMERAS:
        if seen[cam] == 0:
            feats[cam] = None
            continue
        if seen[cam] < n:
            raise TargetError(
                f"not steady: the {cam} camera saw the goal in {seen[cam]} of {n} frames "
                "(place the robot so each camera sees the goal clearly or not at all, "
                "and keep people out of the view)"
            )
        uv = np.array([v[cam] for v in views], dtype=float)
        d = float((uv.max(axis=0) - uv.min(axis=0)).max())
        spread[cam] = d
        if d > steady_tol:
            raise TargetError(
                f"not steady: the goal's centroid in the {cam} camera moved by {d:.3f} of "
                f"the image over {seconds:g} s (at most {steady_tol:.3f}); is the robot "
                "still, and is anything moving in view?"
            )
        med = np.median(uv, axis=0)
        feats[cam] = (float(med[0]), float(med[1]))
    areas = [f.omni_area for f in frames if f.omni_area is not None]
    area = float(np.median(areas)) if feats["omni"] is not None and areas else None
    target = Target(check_name(name), Features(feats["wide"], feats["omni"], area), pose)
    return Recording(target, n, spread, seconds)


class TargetStore:
    """The targets file at ``path``: list, get, add, delete by name. A missing file
    holds no targets; every write goes to a temporary file renamed into place, so a
    crash never leaves half a file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def records(self) -> list[dict[str, Any]]:
        """The raw records (with what the recording measured), in file order."""
        if not self.path.exists():
            return []
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError) as exc:
            raise TargetError(f"cannot read targets from {self.path}: {exc}") from None
        if not isinstance(data, list) or not all(isinstance(d, dict) for d in data):
            raise TargetError(f"{self.path}: expected a list of target records")
        for d in data:
            Target.from_dict(d)  # each record readable by the task, or one line now
        return data

    def targets(self) -> list[Target]:
        return [Target.from_dict(d) for d in self.records()]

    def get(self, name: str) -> dict[str, Any]:
        for d in self.records():
            if d.get("name") == name:
                return d
        known = ", ".join(str(d.get("name")) for d in self.records()) or "none"
        raise TargetError(f"no target {name!r} in {self.path}; known: {known}")

    def add(self, record: dict[str, Any], *, replace: bool = False) -> None:
        """Save ``record`` (a :meth:`Recording.to_dict`); an existing name needs ``replace``."""
        name = str(record["name"])
        rest = [d for d in self.records() if d.get("name") != name]
        if not replace and len(rest) != len(self.records()):
            raise TargetError(
                f"target {name!r} already in {self.path}; pass --replace to record it again"
            )
        self._write([*rest, record])

    def delete(self, name: str) -> None:
        recs = self.records()
        rest = [d for d in recs if d.get("name") != name]
        if len(rest) == len(recs):
            self.get(name)  # raises, naming the known targets
        self._write(rest)

    def _write(self, records: list[dict[str, Any]]) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps(records, indent=2) + "\n")
            os.replace(tmp, self.path)
        except OSError as exc:
            raise TargetError(f"cannot write targets to {self.path}: {exc}") from None
