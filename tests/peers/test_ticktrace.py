"""The tick trace: off by default, marks written per node and lined up per tick."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.peers import ticktrace
from controller.peers.ticktrace import TickTrace, breakdown, load_traces


def test_off_without_the_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv(ticktrace.ENV, raising=False)
    t = TickTrace("hal")
    t.mark(0, "begin")
    t.close()
    assert not t.on and not list(tmp_path.iterdir())


def test_marks_line_up_by_tick(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(ticktrace.ENV, str(tmp_path))
    hal, vision = TickTrace("hal"), TickTrace("vision")
    for k in range(5):
        hal.mark(k, "begin", 1000 * k)
        vision.mark(k, "put", 1000 * k + 300)
        vision.mark(k, "put", 1000 * k + 900)  # a second mark of a stage: the first is kept
    hal.close()
    vision.close()
    tr = load_traces(tmp_path)
    assert tr[3] == {"hal.begin": 3000, "vision.put": 3300}
    spans = [("a", "hal.begin", "vision.put"), ("b", "vision.put", "hal.begin+1")]
    rows = breakdown(tr, spans, skip=0)
    # ticks 0..3 (the last one has no next tick and is left out): 0.3 us and 0.7 us
    assert [(r[0], round(r[1], 3), r[3]) for r in rows] == [("a", 0.3, 4), ("b", 0.7, 4)]
