"""Speculative lockstep ticks (``[hal] speculate``): while vision and the controller
work out tick k's command, the hal steps and renders tick k+1 on a guess of it (the
last command: the explorer holds its torques for 0.3-3 s), and when the command comes
keeps that work if the guess was right, else goes back and does the tick as without.

Going back must be exact, so a run is the same bits with or without speculation
(tests/peers/test_speculation.py, tests/sim_backend/test_snapshot.py). PyBullet's
``saveState`` costs about a physics step, so the state is saved only every
:data:`CHECKPOINT_EVERY` ticks; going back restores that checkpoint and replays the
confirmed ticks since (their commands, physics only). A ``strata stop`` / ``rearm``
that came while a guess was out is done again after going back, as if it had come
before the command; a tick after one, or after a ``sim/place``, starts a new
checkpoint (the replay holds commands only).

Only a simulated hal speculates (:func:`can_speculate`): its state is a simulator's.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

from controller.peers.ticktrace import TickTrace
from hal.drive import DriveHealth
from hal.errors import DriveError

#: ticks between two checkpoints (a miss replays half of it on average)
CHECKPOINT_EVERY = 8
#: guess only while at least this share of the recent ticks' commands repeated the
#: one before (a miss costs about three ticks' gain: below this, guessing loses)...
REPEAT_SHARE = 0.8
#: ... the share an exponential average over about this many ticks
REPEAT_WINDOW = 16


#: what a hardware bundle needs for guesses (sim_backend.hardware.SimHardware has it;
#: a CAN bus to an emulated ODrive on the simulator is lockstep, but its drive's state
#: lives in the emulator, which has no checkpoint)
NEEDS = ("save_state", "restore_state", "discard_state", "step_world")


def can_speculate(hw: Any) -> bool:
    """True if ``hw`` is lockstep and can be checkpointed (:data:`NEEDS`)."""
    return bool(hw.lockstep) and all(callable(getattr(hw, m, None)) for m in NEEDS)


@dataclass
class Outcome:
    """What a speculative tick gave: ``frames`` (camera -> hal.camera.Frame of tick
    k+1, the world advanced) on a hit; else the world back at tick k and ``command``
    (None: none came within the timeout) for the tick to be done as without."""

    hit: bool
    command: Any = None
    frames: dict[str, Any] | None = None


class Speculator:
    """Guesses, checkpoints and rewinds of one lockstep hal (see the module doc).

    ``drive`` is the hal's :class:`~controller.peers.hal_io.GuardedDrive`: its lock is
    held while a guess is stepped and rendered (a ``strata stop`` waits that long, at
    most one tick), its ``ops`` count the operator's stops and rearms.
    """

    def __init__(
        self, hw: Any, drive: Any, every: int = CHECKPOINT_EVERY, trace: Any = None
    ) -> None:
        self.hw = hw
        self.trace = trace if trace is not None else TickTrace("hal", "")
        self.drive = drive
        self.every = max(1, int(every))
        self._checkpoint: Any = None
        self._ops_at_checkpoint = 0
        #: the commands ((left, right) normalised, or None: none came) of the ticks
        #: confirmed since the checkpoint
        self._journal: list[tuple[float, float] | None] = []
        self.guess: tuple[float, float] | None = None
        #: how often the command repeated the one before, lately (0..1)
        self.repeat_share = 1.0
        self.hits = self.misses = self.replayed = self.aborted = 0

    # -- the hal loop's calls ----------------------------------------------------------
    def ready(self) -> bool:
        """Worth a guess: a command to guess from, one that has lately been repeated
        (:data:`REPEAT_SHARE`) and a drive that takes it."""
        return (
            self.guess is not None
            and self.repeat_share >= REPEAT_SHARE
            and self.drive.drive.health is DriveHealth.READY
        )

    def invalidate(self) -> None:
        """The world changed outside a tick (``sim/place``): a new checkpoint is due."""
        self._drop_checkpoint()

    def done_without(self, command: Any) -> None:
        """Tick k was done without a guess (``command`` applied, or None: expired)."""
        got = None if command is None else (command.left, command.right)
        if self._checkpoint is not None:
            self._journal.append(got)
        self._count(got is not None and got == self.guess)
        finite = got is not None and all(math.isfinite(v) for v in got)
        self.guess = got if finite else None

    def _count(self, repeated: bool) -> None:
        self.repeat_share += (float(repeated) - self.repeat_share) / REPEAT_WINDOW

    def tick(self, slot: Any, timeout_s: float, stop: threading.Event) -> Outcome:
        """Step and render tick k+1 on :attr:`guess`, then wait (``slot``, up to
        ``timeout_s`` wall) for tick k's command and keep or undo the work."""
        hw, gd = self.hw, self.drive
        assert self.guess is not None
        deadline = time.monotonic() + timeout_s
        seqs = {name: cam._seq for name, cam in hw.cameras.items()}
        with gd.lock:
            if (
                self._checkpoint is None
                or len(self._journal) >= self.every
                or gd.ops != self._ops_at_checkpoint
            ):
                self._new_checkpoint()
            ops, k = gd.ops, hw.tick
            self.trace.mark(k, "spec.saved")
            frames: dict[str, Any] = {}
            try:
                gd.drive.apply(self.guess[0] * gd.limit, self.guess[1] * gd.limit)
                hw.step_world()
                self.trace.mark(k, "spec.stepped")
                for name, cam in hw.cameras.items():
                    if self._refuted(slot):  # the command came, another: stop guessing
                        break
                    frames[name] = cam.read()
                self.trace.mark(k, "spec.rendered")
            except DriveError:
                frames = {}
            if len(frames) < len(hw.cameras):
                self.aborted += 1
                self._count(False)
                self._rewind(seqs)
                return Outcome(False, slot.wait(max(0.0, deadline - time.monotonic()), stop))
        # the lockstep timeout counts from the tick's publication, as without a guess
        cmd = slot.wait(max(0.0, deadline - time.monotonic()), stop)
        with gd.lock:
            hit = cmd is not None and (cmd.left, cmd.right) == self.guess
            self._count(hit)
            if hit and gd.ops == ops:
                hw.tick += 1
                self._journal.append(self.guess)
                self.hits += 1
                return Outcome(True, cmd, frames)
            self.misses += 1
            self._rewind(seqs)
            for op in gd.op_log[ops:]:  # a stop or rearm while the guess was out
                gd.redo(op)
        return Outcome(False, cmd)

    def close(self) -> None:
        self._drop_checkpoint()

    def _refuted(self, slot: Any) -> bool:
        """The tick's command is in (from the bus thread) and is not the guess."""
        cmd = slot.command
        return cmd is not None and (cmd.left, cmd.right) != self.guess

    # -- internals ---------------------------------------------------------------------
    def _new_checkpoint(self) -> None:
        self._drop_checkpoint()
        self._checkpoint = self.hw.save_state()
        self._ops_at_checkpoint = self.drive.ops

    def _drop_checkpoint(self) -> None:
        if self._checkpoint is not None:
            self.hw.discard_state(self._checkpoint)
        self._checkpoint = None
        self._journal = []

    def _rewind(self, seqs: dict[str, int]) -> None:
        """Back to the last confirmed tick: the checkpoint, then its journal replayed
        (physics only: the renders of those ticks changed nothing but frame counters)."""
        hw, gd = self.hw, self.drive
        hw.restore_state(self._checkpoint)
        for c in self._journal:
            if c is None:
                hw.drive.expire_command()
            else:
                try:
                    gd.drive.apply(c[0] * gd.limit, c[1] * gd.limit)
                except DriveError:  # refused then too (and counted then)
                    pass
            hw.advance()
        self.replayed += len(self._journal)
        for name, seq in seqs.items():
            hw.cameras[name]._seq = seq
