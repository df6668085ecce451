"""Progress on the terminal for long work: a bar on a TTY, a line now and then in a log."""

from __future__ import annotations

import sys
import time


class Progress:
    """``update(done)`` as work goes; ``close()`` at the end. Writes to stderr."""

    def __init__(self, total: int, unit: str, *, label: str = "", enabled: bool = True) -> None:
        self.total = max(1, int(total))
        self.unit = unit
        self.label = label
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.t0 = time.monotonic()
        self._first: tuple[float, int] | None = None  # (time, done) of the first update
        self._last_print = 0.0
        self._last_pct = -1
        self.done = 0

    def update(self, done: int) -> None:
        self.done = done
        if not self.enabled:
            return
        now = time.monotonic()
        if self._first is None:
            self._first = (now, done)
        pct = int(100 * done / self.total)
        if self.tty:
            if now - self._last_print < 0.1 and done < self.total:
                return
        elif pct // 10 == self._last_pct // 10 and done < self.total:
            return
        self._last_print, self._last_pct = now, pct
        # the rate from the first update on: the wait before the first unit (a start-up)
        # is not the work's rate, and with no unit done since there is none to show
        t1, d1 = self._first
        rate = (done - d1) / (now - t1) if now > t1 and done > d1 else 0.0
        speed = ""
        if rate > 0:
            speed = f" {_rate(rate)} {self.unit}/s, eta {(self.total - done) / rate:.0f} s"
        width = 30
        fill = int(width * done / self.total)
        text = (
            f"{self.label}{'[' + '#' * fill + '.' * (width - fill) + '] ' if self.tty else ''}"
            f"{done}/{self.total} {self.unit} ({pct}%){speed}"
        )
        sys.stderr.write(("\r" + text) if self.tty else (text + "\n"))
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _rate(r: float) -> str:
    """A rate readable at any size: 150, 12.5, 0.42."""
    return f"{r:.0f}" if r >= 100 else f"{r:.1f}" if r >= 1 else f"{r:.2f}"
