"""``strata demo --robots 2``: every exploration phase split over two robots, the
builds and the task on one, the whole experiment to its report."""

from __future__ import annotations

import contextlib
import io
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from controller.demo.pipeline import run_demo
from controller.learning import load
from controller.mcaplog.reader import iter_decoded
from tests.demo.test_demo import TINY

# slow: a whole tiny demo, about ten phases, each a start of the stack's processes
# (105 s on 2 cores shared at a load of 19)
pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


def test_demo_with_two_robots_splits_each_exploration_and_pools_it(tmp_path: Path) -> None:
    console = io.StringIO()
    with contextlib.redirect_stderr(console):
        res = run_demo(tmp_path, seed=3, budget=TINY, progress=True, robots=2)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["robots"] == 2
    assert all(p["ok"] for p in run["phases"])
    period = run["config"]["hal"]["period_s"]
    explores = [p for p in run["phases"] if p["name"].startswith("explore")]
    assert explores and all(p["robots"] == 2 for p in explores)
    assert all(p["robots"] == 1 for p in run["phases"] if not p["name"].startswith("explore"))
    for p in explores:
        # the phase's robot time is the total: each robot ran half of it
        assert p["ticks"] == 2 * round(p["robot_s"] / 2 / period), p
        assert f"[{p['name']}] " in console.getvalue()
        clocks = Counter(
            m.topic for m in iter_decoded(tmp_path / p["log"]) if m.topic.endswith("/clock")
        )
        each = round(p["robot_s"] / 2 / period)
        assert clocks == {"strata/r0/clock": each, "strata/r1/clock": each}, p["name"]
    with np.load(tmp_path / "data0.npz") as z:
        assert set(np.unique(z["robot"])) == {0, 1}
        assert np.all(np.diff(z["robot"]) >= 0)
    h = load(tmp_path / "hierarchy.npz")
    assert [L.n_modules for L in h.layers] == res.counts and res.counts[0] > 0
    # the task: one robot, r0
    task = {m.topic.split("/")[1] for m in iter_decoded(tmp_path / "task.mcap")}
    assert task == {"r0"}
    assert res.report is not None and res.report.exists()
