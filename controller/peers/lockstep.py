"""Which wheel command the hal applies, and when: the lockstep gate of a simulated
hal, the wall-clock gate of a real one.

In lockstep the hal opens tick k (:meth:`LockstepGate.begin`), publishes the tick's
sensors, then waits (:meth:`LockstepGate.wait`) until the command answering tick k
has come (:meth:`LockstepGate.offer`, from the bus thread) or the timeout passed: so
a run is the same however fast the peers are. On the wall clock commands are applied
as they arrive, if :class:`WallClockGate` admits them.
"""

from __future__ import annotations

import threading
from typing import Any


class LockstepGate:
    """The command slot of the current tick: one command per tick, that tick's."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.tick = 0
        self.command: Any = None

    def begin(self, tick: int) -> None:
        """Tick ``tick`` starts: its slot is empty."""
        with self._cond:
            self.tick, self.command = tick, None

    def offer(self, cmd_tick: int, command: Any) -> tuple[str, str] | None:
        """Fill the slot with ``command`` if it answers the current tick and is the
        first to; else (drop reason, detail): ``duplicate``, ``stale`` or ``future``."""
        with self._cond:
            if cmd_tick == self.tick and self.command is None:
                self.command = command
                self._cond.notify_all()
                return None
            if cmd_tick == self.tick:
                return "duplicate", f"tick {cmd_tick}"
            if cmd_tick < self.tick:
                return "stale", f"tick {cmd_tick} < {self.tick}"
            return "future", f"tick {cmd_tick} > {self.tick}"

    def wait(self, timeout_s: float, stop: threading.Event) -> Any:
        """The current tick's command, waiting up to ``timeout_s`` (wall) for it; None
        if it did not come (or ``stop`` was set and the wait ended)."""
        with self._cond:
            if self.command is None:
                self._cond.wait_for(
                    lambda: self.command is not None or stop.is_set(), timeout=timeout_s
                )
            return self.command


class WallClockGate:
    """Which wheel commands a wall-clock hal (a real robot) applies, by their tick.

    Commands are applied the moment they arrive, so without a check a frozen
    controller's backlog (after SIGCONT it answers every queued vision message at
    once), a replayed or a duplicated command would drive the wheels again on torques
    decided long ago. A command is applied only if it answers a tick no older than
    ``max_age_ticks`` (the drive's command timeout in ticks: older is what the
    watchdog would already have stopped), not from the future, and newer than the
    last one applied. Returns the drop reason, or None to apply.
    """

    def __init__(self, max_age_ticks: int) -> None:
        self.max_age_ticks = max(1, int(max_age_ticks))
        self.last_applied: int | None = None
        self._lock = threading.Lock()

    def admit(self, cmd_tick: int, current_tick: int) -> str | None:
        with self._lock:
            if cmd_tick > current_tick:
                return "future"
            if cmd_tick < current_tick - self.max_age_ticks:
                return "stale"
            if self.last_applied is not None and cmd_tick <= self.last_applied:
                return "duplicate" if cmd_tick == self.last_applied else "stale"
            self.last_applied = cmd_tick
            return None


class OncePerTick:
    """At most one input acted on per tick, ticks increasing: a flood of inputs for
    the current tick (or older ones) from one peer is counted, not answered, so it
    costs a drop counter, not a segmentation or a command each.

    A tick lower than the last one is taken again once ``reset_after_s`` (wall, s of
    ``clock``) passed without an admitted input: a restarted hal counts from 0.
    """

    def __init__(self, reset_after_s: float = 2.0, clock: Any = None) -> None:
        import time

        self.reset_after_s = float(reset_after_s)
        self.clock = clock or time.monotonic
        self.last: int | None = None
        self._when = 0.0
        self._lock = threading.Lock()

    def admit(self, tick: int) -> str | None:
        """None to act on ``tick``; else the drop reason (``duplicate``, ``stale``)."""
        with self._lock:
            now = self.clock()
            if self.last is not None and tick <= self.last:
                if now - self._when < self.reset_after_s:
                    return "duplicate" if tick == self.last else "stale"
            self.last, self._when = tick, now
            return None
