"""Learning a hierarchy outside the peers: from a recorded exploration
(:mod:`.from_log`, ``strata train``) and in-process on the simulator
(:mod:`.simulator`, ``strata train-sim``). The demo's curriculum, which runs the same
learning on the distributed stack phase by phase, is :mod:`controller.demo.pipeline`."""
