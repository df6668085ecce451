"""The ``[hal]`` table: which hardware backend, the control period, the drive.

Checked by the one coercer (:mod:`hal.coerce`), as every table of the run config is.
The ``[can]`` table is :class:`hal.can.config.CanConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from hal.can.config import CanConfig
from hal.coerce import Section, setting
from hal.drive import DriveConfig


def _backend(name: str) -> str | None:
    """None if ``name`` is a registered hardware backend, else what is wanted."""
    from hal.registry import HARDWARE_BACKENDS  # lazy: the registry imports the bases

    if name in HARDWARE_BACKENDS:
        return None
    return "one of " + ", ".join(repr(n) for n in sorted(HARDWARE_BACKENDS))


@dataclass
class HalConfig(Section):
    """backend: a hardware backend of :mod:`hal.registry` ("sim": PyBullet, "can":
    ODrive CANSimple motor drivers). period_s: the control period, s.
    lockstep_timeout_s: sim: a tick with no command after this long (wall, s) runs the
    command-timeout action and advances. ready_timeout_s: sim: how long the hal peer
    waits for its subscribers before the first tick, s. speculate: sim: step and render
    the next tick on a guess of the command while it is on its way, kept only when
    right (controller.peers.speculation: the same bits either way)."""

    WHERE = "hal"

    backend: str = setting("sim", check=_backend)
    period_s: float = setting(0.0333333333333, gt=0)
    lockstep_timeout_s: float = setting(0.15, gt=0)
    ready_timeout_s: float = setting(30.0, gt=0)
    speculate: bool = setting(False)
    drive: DriveConfig = setting(default_factory=DriveConfig)


class RunConfig(Protocol):
    """What a hardware backend reads of the run config (``controller.config``'s
    ``StrataConfig`` is one; hal does not import it): the ``[hal]`` and ``[can]``
    tables. A backend that reads more (the simulator's ``[sim]``) declares its own."""

    @property
    def hal(self) -> HalConfig: ...

    @property
    def can(self) -> CanConfig: ...
