"""Progress lines: the rate is the work's, from the first update on."""

from __future__ import annotations

import time

import pytest

from controller.progress import Progress


def test_no_rate_before_work_is_seen_and_the_startup_wait_is_not_in_it(
    capsys: pytest.CaptureFixture[str],
) -> None:
    bar = Progress(100, "ticks")
    time.sleep(0.3)  # a start-up wait before the first unit
    bar.update(1)
    first = capsys.readouterr().err
    # one tick after a long wait is no rate (it was "0.30 ticks/s, eta 23653 s")
    assert first == "1/100 ticks (1%)\n"
    time.sleep(0.05)
    bar.update(50)
    line = capsys.readouterr().err
    rate = float(line.split(") ")[1].split()[0])
    assert rate > 49 / 0.3  # measured from the first update, not from the start
    assert "eta" in line
