"""Peer tests print what they measured in a "peer figures" section at the end of the
run (visible without ``-s``), as the fault tests do."""

from __future__ import annotations

from collections.abc import Callable

import pytest

_FIGURES: list[str] = []


@pytest.fixture
def figure(request: pytest.FixtureRequest) -> Callable[[str], None]:
    """``figure("text")``: one line in the summary, prefixed with the test's name."""

    def add(text: str) -> None:
        _FIGURES.append(f"{request.node.name}: {text}")

    return add


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if _FIGURES:
        terminalreporter.section("peer figures")
        for line in _FIGURES:
            terminalreporter.write_line(line)
