"""A real run's log, shared by the plot and replay tests: the whole stack (hal with a
PyBullet world, vision, explorer, recorder) as processes on loopback."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.config import load_config
from controller.run import run_stack

#: ticks of the shared run (~4 s of wall time on this machine)
RUN_TICKS = 240
RUN_SEED = 7


@pytest.fixture(scope="session")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cfg = load_config(seed=RUN_SEED)
    record = tmp_path_factory.mktemp("run") / "run.mcap"
    res = run_stack(cfg, seconds=RUN_TICKS * cfg.hal.period_s, record=record, progress=False)
    assert res.ok, res.exit_codes
    assert record.is_file()
    return record
