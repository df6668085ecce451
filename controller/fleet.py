"""Several robots in one run (``strata run --robots N``): their ids, their seeds, their
configs, and how many this machine holds.

Robot ids: one robot keeps the config's ``robot.id`` (``r0`` by default); N > 1 are
``r0 .. r(N-1)``. Seeds: robot 0 runs with the run's seed, so one robot is exactly the
run it always was; robot i >= 1 with :func:`robot_seed` (numpy's ``SeedSequence`` of
``(seed, i)``: independent streams, the same for the same seed and i). The world,
the random explorer and the learner's random torques of robot i all take that seed;
the learner derives the same per-robot seeds from its own (``learning.seed``).

How many: one simulated robot keeps about one core busy (its hal renders both
cameras, its vision segments them); :data:`ROBOTS_PER_CORE` robots per usable core
is the most a run accepts (:func:`check_robots`). Beyond that every robot's tick
waits behind the others' and the aggregate rate no longer grows (bench/pipeline.py
--robots), while the lockstep's wait for a tick's command (``hal.lockstep_timeout_s``)
comes nearer to running out: a tick then advances without its command and the run
stops being the same for the same seed.
"""

from __future__ import annotations

import copy
import os

import numpy as np

from controller.config import StrataConfig
from hal.errors import StrataError

__all__ = [
    "ROBOTS_PER_CORE",
    "check_robots",
    "max_robots",
    "robot_config",
    "robot_ids",
    "robot_seed",
    "usable_cores",
]

#: the most robots a run holds per usable core (see the module docstring)
ROBOTS_PER_CORE = 2


def robot_ids(n: int, base: str = "r0") -> list[str]:
    """The ids of a run of ``n`` robots: ``[base]`` for one, else ``r0 .. r(n-1)``."""
    return [base] if n == 1 else [f"r{i}" for i in range(n)]


def robot_seed(seed: int, index: int) -> int:
    """Robot ``index``'s seed in a run seeded ``seed``: ``seed`` itself for robot 0,
    else the first 32-bit word of ``numpy.random.SeedSequence([seed, index])``."""
    if index == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def usable_cores() -> int:
    """The cores this process may run on (its affinity, else the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def max_robots(cores: int | None = None) -> int:
    return ROBOTS_PER_CORE * (usable_cores() if cores is None else max(1, int(cores)))


def check_robots(n: int, cores: int | None = None) -> None:
    """A :class:`StrataError` (one line) unless ``1 <= n <= max_robots(cores)``."""
    if n < 1:
        raise StrataError(f"--robots must be at least 1, got {n}")
    most = max_robots(cores)
    if n > most:
        c = usable_cores() if cores is None else cores
        raise StrataError(
            f"--robots {n}: this machine holds at most {most} simulated robots "
            f"({ROBOTS_PER_CORE} per usable core, {c} cores; one robot keeps about one core busy)"
        )


def robot_config(cfg: StrataConfig, index: int, robot: str) -> StrataConfig:
    """Robot ``index``'s copy of the run's config: its id, its seeds (robot 0's are the
    run's own)."""
    rc = copy.deepcopy(cfg)
    rc.robot.id = robot
    rc.seed = robot_seed(cfg.seed, index)
    rc.learning.seed = robot_seed(cfg.learning.seed, index)
    return rc
