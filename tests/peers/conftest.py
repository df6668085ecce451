"""Peer tests print what they measured in a "peer figures" section at the end of the
run (visible without ``-s``), as the fault tests do."""

from tests.util import figures_section

figure, pytest_terminal_summary = figures_section("peer figures")
