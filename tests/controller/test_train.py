"""strata train --log: the bottom layer learned offline from a recorded exploration."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.config import learning_config, load_config
from controller.learning.store import load
from controller.run import PACKAGE_ROOT, peer_env, run_stack
from controller.training.from_log import frames_from_log, train_bottom, transitions_from_frames
from tests.controller.test_pipeline import read_log

SECONDS = 40.0


@pytest.fixture(scope="module")
def exploration(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rec = tmp_path_factory.mktemp("train") / "explore.mcap"
    res = run_stack(load_config(seed=4), seconds=SECONDS, record=rec, progress=False)
    assert res.ok, res.exit_codes
    return rec


def test_frames_are_the_logged_vision_and_commands(exploration: Path) -> None:
    lf = frames_from_log(exploration)
    log = read_log(exploration)
    n = round(SECONDS / lf.period_s)
    assert lf.ticks == lf.paired == len(lf.frames) == n
    for k in (0, n // 2, n - 1):
        v, c = log["vision/goal"][k][1], log["wheels/command"][k][1]
        assert lf.frames[k].torques == (c.left, c.right)
        w = lf.frames[k].views["wide"]
        assert (w is None) == (not v.goal_wide.visible)
        if w is not None:
            assert w == (v.goal_wide.u, v.goal_wide.v)


def test_train_cli_builds_a_loadable_hierarchy_equal_to_the_same_learning_in_process(
    exploration: Path, tmp_path: Path
) -> None:
    out = tmp_path / "h.npz"
    r = subprocess.run(
        [sys.executable, "-m", "controller", "train", "--log", str(exploration), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
    )
    assert r.returncode == 0, r.stderr
    assert f"hierarchy: {out}" in r.stdout and "modules" in r.stderr
    h = load(out)
    assert len(h.layers) == 1 and h.layers[0].n_modules >= 1
    # the same frames learned directly (as the learner peer does online) give the same layer
    lf = frames_from_log(exploration)
    lcfg = learning_config(lf.config)
    h2, _ = train_bottom(transitions_from_frames(lf.frames, lcfg), lcfg)
    assert h.layers[0].n_modules == h2.layers[0].n_modules
    np.testing.assert_array_equal(h.layers[0].goals, h2.layers[0].goals)
    np.testing.assert_array_equal(h.layers[0].Q, h2.layers[0].Q)


def test_not_an_exploration_log_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file")
    r = subprocess.run(
        [sys.executable, "-m", "controller", "train", "--log", str(bad), "-o", str(tmp_path / "h")],
        capture_output=True,
        text=True,
        timeout=60,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
    )
    assert r.returncode != 0 and "Traceback" not in r.stderr and "error" in r.stderr


def test_offline_transitions_equal_the_learner_peers_online_ones(tmp_path: Path) -> None:
    """The learner peer exploring online and `strata train --log` on its log cut the
    same transitions, and so build the same bottom layer."""
    from controller.learning.transition_store import load_transitions

    cfg = load_config(seed=6)
    rec, data = tmp_path / "explore.mcap", tmp_path / "data0.npz"
    res = run_stack(
        cfg,
        seconds=30.0,
        record=rec,
        progress=False,
        controller="learner",
        controller_args=[
            "--mode",
            "explore",
            "--level",
            "0",
            "--hierarchy",
            str(tmp_path / "h.npz"),
            "--data-out",
            str(data),
        ],
    )
    assert res.ok, res.exit_codes
    online = load_transitions(data)
    lf = frames_from_log(rec)
    lcfg = learning_config(lf.config)
    offline = transitions_from_frames(lf.frames, lcfg)
    assert len(online) == len(offline) > 10
    for f in type(online).FIELDS:
        np.testing.assert_array_equal(getattr(online, f), getattr(offline, f), err_msg=f)
    out = tmp_path / "offline.npz"
    from controller.training.from_log import train_from_log

    train_from_log(rec, out)
    h_online, _ = train_bottom(online, lcfg)
    np.testing.assert_array_equal(load(out).layers[0].Q, h_online.layers[0].Q)
