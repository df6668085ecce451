"""Evaluation of the layered controller on the paper's task (issue 4): the evaluation
(:mod:`.evaluate`, ``strata evaluate``), its episodes and baselines (:mod:`.runner`, on
:mod:`controller.sim`) and its table and figures (:mod:`.report`). Hierarchies to
evaluate come from ``strata demo`` or :mod:`controller.training.simulator`."""
