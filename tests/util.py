"""Small helpers the tests share."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def wait_until(pred: Callable[[], bool], timeout_s: float = 5.0, poll_s: float = 0.01) -> bool:
    """Poll ``pred`` every ``poll_s`` until it holds or ``timeout_s`` passes; its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(poll_s)
    return pred()


def figures_section(title: str) -> tuple[Any, Any]:
    """A ``figure`` fixture and the ``pytest_terminal_summary`` hook that prints its lines
    in a section ``title`` at the end of the run (visible without ``-s``), for a
    folder's conftest: ``figure, pytest_terminal_summary = figures_section("...")``."""
    import pytest

    lines: list[str] = []

    @pytest.fixture
    def figure(request: pytest.FixtureRequest) -> Callable[[str], None]:
        """``figure("text")``: one line in the summary, prefixed with the test's name."""

        def add(text: str) -> None:
            lines.append(f"{request.node.name}: {text}")

        return add

    def summary(terminalreporter: Any) -> None:
        if lines:
            terminalreporter.section(title)
            for line in lines:
                terminalreporter.write_line(line)

    return figure, summary
