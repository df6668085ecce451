"""A tiny sweep grid shared by the sweep tests: one short training (8 robot s, bottom
layer only, one pass) and six 2 s episodes, so each test stays well under a minute on
an unloaded 2-core machine."""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Any

import pytest

TINY = """
[sweep]
name = "tiny"
seeds = [0]
max_passes = 1

[budgets]
b8 = [8]

[settings.default]

[episodes]
starts = 3
max_s = 2.0
targets = ["front"]
strategies = ["layered", "bottom"]
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session")
def tiny_toml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("sweepcfg") / "tiny.toml"
    p.write_text(TINY)
    return p


@pytest.fixture(scope="session")
def serial_run(tiny_toml: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The tiny sweep run in this process: its document (wall times stripped) and cache."""
    from controller.sweep import engine, report
    from controller.sweep.config import load_sweep
    from controller.sweep.tasks import code_version

    sc, base = load_sweep(tiny_toml)
    plan = engine.build_plan(sc, base)
    cache = engine.Cache(tmp_path_factory.mktemp("serial") / "cache")
    trains, eps, st = engine.run_plan(plan, cache, progress=False)
    doc = report.build_doc(sc, plan, trains, eps, {**st.__dict__, "where": "here"}, code_version())
    return {"raw": doc, "doc": report.strip_wall(doc), "cache": cache.root, "plan": plan, "sc": sc}
