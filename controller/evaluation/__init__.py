"""Evaluation of the layered controller on the paper's task (issue 4): in-process
episodes on the simulator (:mod:`controller.simsession`), the baselines, and a way to
learn a hierarchy without the distributed stack (:mod:`controller.evaluation.train`)."""
