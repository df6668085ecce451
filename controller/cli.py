"""The ``strata`` entry point (``pyproject.toml``): the commands are in :mod:`controller.commands`."""

from controller.commands import build_parser, main

__all__ = ["build_parser", "main"]
