"""Fault tests print what they measured in a "fault figures" section at the end of
the run (visible without ``-s``)."""

from tests.util import figures_section

figure, pytest_terminal_summary = figures_section("fault figures")
