"""``strata train --log A B C``: the experience of several runs pooled (a battery change
between runs), each log cut alone, and the upper layer built from the logs that
explored it, over the same lower layer rebuilt from its logs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.config import learning_config, load_config
from controller.learning import Hierarchy, load
from controller.learning.transition_store import load_transitions
from controller.learning.transitions import Transitions
from controller.run import PACKAGE_ROOT, peer_env, run_stack
from controller.training.from_log import (
    frames_from_log,
    train_from_logs,
    transitions_from_frames,
    upper_from_log,
)
from hal.errors import ConfigError

pytestmark = pytest.mark.slow  # three short runs of the whole stack (~60-90 s on 2 loaded cores)


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("pool")
    out = {}
    for name, seed in (("a", 3), ("b", 4)):  # two batteries' worth of random motion
        cfg = load_config(seed=seed)
        res = run_stack(cfg, seconds=40.0, record=d / f"{name}.mcap", progress=False)
        assert res.ok, res.exit_codes
        out[name] = d / f"{name}.mcap"
    train_from_logs([out["a"], out["b"]], d / "h0.npz")
    cfg = load_config(seed=5)
    res = run_stack(
        cfg,
        seconds=40.0,
        record=d / "c.mcap",
        progress=False,
        controller="learner",
        controller_args=[
            *("--mode", "explore", "--level", "1", "--hierarchy", str(d / "h0.npz")),
            *("--data-out", str(d / "data1.npz"), "--wait-recorder"),
        ],
    )
    assert res.ok, res.exit_codes
    out.update(c=d / "c.mcap", h0=d / "h0.npz", data1=d / "data1.npz", dir=d)
    return out


def test_bottom_logs_are_cut_one_by_one_and_pooled(logs, tmp_path: Path) -> None:
    res = train_from_logs([logs["a"], logs["b"]], tmp_path / "h.npz")
    lcfg = learning_config(frames_from_log(logs["a"]).config)  # the first log's seed (3)
    assert res["seed"] == 3
    parts = [
        transitions_from_frames(frames_from_log(p).frames, lcfg) for p in (logs["a"], logs["b"])
    ]
    assert res["transitions"] == len(parts[0]) + len(parts[1]) > 20
    h = Hierarchy(lcfg)
    h.build_layer(0, parts[0].concat(parts[1]), max_passes=5)
    np.testing.assert_array_equal(load(tmp_path / "h.npz").layers[0].Q, h.layers[0].Q)
    # one stream of both logs' frames would make a transition across the join
    joined = transitions_from_frames(
        frames_from_log(logs["a"]).frames + frames_from_log(logs["b"]).frames, lcfg
    )
    assert len(joined) != res["transitions"] or not all(
        np.array_equal(getattr(joined, f), getattr(parts[0].concat(parts[1]), f))
        for f in Transitions.FIELDS
    )


def test_the_upper_layer_is_built_from_its_logs_events(logs, tmp_path: Path) -> None:
    up = upper_from_log(logs["c"])
    assert up is not None and up.level == 1 and up.bad == 0
    online = load_transitions(logs["data1"])  # what the learner kept online
    offline = Transitions.from_list(up.items)
    assert len(offline) == len(online) > 0
    for f in Transitions.FIELDS:
        np.testing.assert_array_equal(getattr(offline, f), getattr(online, f), err_msg=f)
    r = subprocess.run(
        [
            sys.executable,
            *("-m", "controller", "train", "--log"),
            *(str(logs[k]) for k in ("a", "b", "c")),
            *("-o", str(tmp_path / "h.npz")),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
    )
    assert r.returncode == 0, r.stderr
    assert "exploration of layer 1" in r.stderr and "layer 1: " in r.stderr
    h = load(tmp_path / "h.npz")
    assert len(h.layers) == 2
    np.testing.assert_array_equal(h.layers[0].Q, load(logs["h0"]).layers[0].Q)


def test_an_upper_log_over_other_lower_layers_is_refused(logs, tmp_path: Path) -> None:
    with pytest.raises(
        ConfigError, match="explored layer 1 over lower layers of .* do not rebuild"
    ):
        train_from_logs([logs["a"], logs["c"]], tmp_path / "h.npz")
    with pytest.raises(ConfigError, match="no random-exploration log"):
        train_from_logs([logs["c"]], tmp_path / "h.npz")
    cfg = load_config(seed=3)
    assert learning_config(cfg).seed == 3
