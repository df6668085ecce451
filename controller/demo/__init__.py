"""``strata demo``: the paper's experiment (Takahashi & Asada, section 3) from scratch on
the distributed stack, and its report. See ``docs/demo.md``."""

from controller.demo.pipeline import BUDGETS, Budget, DemoResult, PhaseRecord, run_demo

__all__ = ["BUDGETS", "Budget", "DemoResult", "PhaseRecord", "run_demo"]
