"""``python -m controller.mcaplog``: the ``strata log`` tools alone (:mod:`controller.commands.log`)."""

from controller.commands.log import main

__all__ = ["main"]
