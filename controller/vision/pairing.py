"""Pairing the cameras' frames of one tick, by sequence number, against hostile input.

The hal publishes each camera's frame of tick k with sequence number k, the frames of
a tick right after each other, ticks in order. :class:`FramePairer` holds the frames
of incomplete ticks until every camera's has come, and bounds what it holds: a
sequence number from a replay or an attacker (far future, far past, a flood of
distinct ticks) must neither grow memory nor push out the real tick waiting for its
second half (tests/peers/test_vision_pairing.py: pruning everything older than the
newest frame let one frame with a huge sequence number lose the real tick).
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from typing import Any

#: ``on_drop(topic, reason, detail)``, e.g. :meth:`controller.bus.Node.drop`
DropSink = Callable[[str, str, str], None]


class FramePairer:
    """Frames in (:meth:`add`), each tick's complete set out. Thread-safe.

    ``max_pending``: at most this many incomplete ticks are held; ``wait_s`` (wall, s
    of ``clock``): a tick whose first frame came this long ago is not getting the
    rest. Every frame given up is counted in :attr:`drops` ((topic, reason) -> n,
    topic ``camera/<name>/image`` or ``camera/*/image``) and passed to ``on_drop``.
    """

    def __init__(
        self,
        cameras: Iterable[str],
        *,
        max_pending: int = 30,
        wait_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        on_drop: DropSink | None = None,
    ) -> None:
        self.cameras = tuple(cameras)
        self.max_pending = int(max_pending)
        self.wait_s = float(wait_s)
        self.clock = clock
        self.on_drop = on_drop
        self.drops: Counter[tuple[str, str]] = Counter()
        self.paired = 0
        self.pending_max = 0  # the most incomplete ticks ever held at once
        self._pending: dict[int, dict[str, Any]] = {}
        self._born: dict[int, float] = {}  # seq -> clock() of its first frame
        self._last_done: int | None = None  # the newest paired tick
        self._lock = threading.Lock()

    @property
    def pending(self) -> int:
        """How many incomplete ticks are held now."""
        with self._lock:
            return len(self._pending)

    def add(self, camera: str, seq: int, frame: Any) -> dict[str, Any] | None:
        """Hold ``frame`` of ``camera`` for tick ``seq``; once every camera's frame of
        that tick is in: camera -> frame, else None. A second frame of a camera for the
        same tick is dropped (``duplicate``). ``camera`` must be one of :attr:`cameras`."""
        with self._lock:
            slot = self._pending.get(seq)
            if slot is None:
                slot = self._pending[seq] = {}
                self._born[seq] = self.clock()
            if camera in slot:
                self._drop(f"camera/{camera}/image", "duplicate", f"seq {seq}")
                return None
            slot[camera] = frame
            if len(slot) < len(self.cameras):
                self._give_up_unpaired()
                return None
            frames = self._pending.pop(seq)
            del self._born[seq]
            self._last_done = seq
            self.paired += 1
            return frames

    def _give_up_unpaired(self) -> None:
        """Keep at most ``max_pending`` incomplete ticks (called with the lock held).

        First a tick that has waited ``wait_s`` for its other frames is given up (this
        heals whatever a burst of bad frames left behind); then, while there are too
        many, the one farthest from the newest paired tick: a far-future or far-past
        sequence number is a replay or a hostile frame, never the hal's next tick.
        Before any tick paired: the oldest arrival.
        """
        self.pending_max = max(self.pending_max, len(self._pending))
        now = self.clock()
        for s in [s for s, t in self._born.items() if now - t > self.wait_s]:
            del self._pending[s], self._born[s]
            self._drop("camera/*/image", "unpaired", f"seq {s}: waited {self.wait_s} s")
        while len(self._pending) > self.max_pending:
            last = self._last_done
            if last is None:
                victim = next(iter(self._pending))
            else:
                victim = max(self._pending, key=lambda s: abs(s - last))
            del self._pending[victim], self._born[victim]
            self._drop("camera/*/image", "unpaired", f"seq {victim}")

    def _drop(self, topic: str, reason: str, detail: str) -> None:
        self.drops[(topic, reason)] += 1
        if self.on_drop is not None:
            self.on_drop(topic, reason, detail)
