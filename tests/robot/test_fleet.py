"""Several robots, one learner (issue 16): real peers as processes on loopback Zenoh, a
real PyBullet world per robot, the MCAP log read back."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from controller import messages
from controller.config import learning_config, load_config
from controller.fleet import (
    ROBOTS_PER_CORE,
    check_robots,
    max_robots,
    robot_config,
    robot_ids,
    robot_seed,
)
from controller.learning.transitions import FeatureFrame, bottom_transitions
from controller.mcaplog.reader import iter_decoded, read_metadata
from controller.peers.learner_peer import pool, pooled_figures
from controller.run import PACKAGE_ROOT, peer_env, run_stack
from controller.task import Features
from hal.errors import StrataError

SECONDS = 3.0  # robot time per robot: 90 ticks each at 30 Hz


def learner_run(out: Path, robots: int = 2, seed: int = 5) -> Any:
    cfg = load_config(seed=seed)
    cfg.hal.lockstep_timeout_s = 3.0  # a loaded machine must not advance a tick uncommanded
    args = ["--mode", "explore", "--level", "0", "--data-out", str(out / "data0.npz")]
    args += ["--wait-recorder", "--vision-timeout", "6"]
    res = run_stack(
        cfg,
        seconds=SECONDS,
        record=out / "run.mcap",
        controller="learner",
        controller_args=args,
        log_dir=out / "logs",
        progress=False,
        robots=robots,
    )
    return cfg, res


def frames_of(path: Path, robot: str, period_s: float) -> list[FeatureFrame]:
    """Robot ``robot``'s per-frame stream as its own channels in the log hold it."""
    vision: dict[int, Any] = {}
    cmds: dict[int, Any] = {}
    topics = [messages.key(robot, "vision/goal"), messages.key(robot, "wheels/command")]
    for m in iter_decoded(path, topics=topics):
        (vision if m.topic.endswith("/vision/goal") else cmds).setdefault(
            int(m.message.tick), m.message
        )
    return [
        FeatureFrame(
            Features.from_message(vision[t]).views(),
            (float(cmds[t].left), float(cmds[t].right)),
            period_s,
        )
        for t in sorted(vision)
        if t in cmds
    ]


@pytest.fixture(scope="module")
def two(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("fleet")
    cfg, res = learner_run(out)
    return {"out": out, "cfg": cfg, "res": res}


def test_two_robots_both_logged_in_their_own_worlds(two: dict[str, Any]) -> None:
    res, out = two["res"], two["out"]
    assert res.ok, res.exit_codes
    ticks = round(SECONDS / two["cfg"].hal.period_s)
    assert res.robots == {"r0": ticks, "r1": ticks}
    # one process per robot for hal and vision, one learner and one recorder for both
    assert sorted(res.exit_codes) == sorted(
        ["hal-r0", "hal-r1", "vision-r0", "vision-r1", "learner", "recorder"]
    )
    seqs: dict[str, list[int]] = defaultdict(list)
    poses: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for m in iter_decoded(out / "run.mcap"):
        seqs[m.topic].append(int(m.sequence))
        if m.topic.endswith("/sim/pose"):
            poses[m.topic].append((float(m.message.robot.x), float(m.message.robot.y)))
    for r in ("r0", "r1"):
        for topic in ("camera/wide/image", "camera/omni/image", "vision/goal", "wheels/command"):
            got = seqs[messages.key(r, topic)]
            assert sorted(got) == list(range(ticks)), (r, topic, len(got))
        for topic in ("clock", "sim/pose", "wheels/state", "learner/activations"):
            assert len(seqs[messages.key(r, topic)]) == ticks, (r, topic)
    # each its own world: the robots start apart
    assert poses["strata/r0/sim/pose"][0] != poses["strata/r1/sim/pose"][0]
    assert read_metadata(out / "run.mcap")["strata.robots"] == {"robots": "r0,r1"}


def test_transitions_pooled_robot_by_robot_none_spanning_two(two: dict[str, Any]) -> None:
    out, cfg = two["out"], two["cfg"]
    with np.load(out / "data0.npz") as z:
        pooled = {k: z[k] for k in z.files}
    robot_of = pooled.pop("robot")
    assert set(np.unique(robot_of)) == {0, 1}
    assert np.all(np.diff(robot_of) >= 0)  # robot 0's, then robot 1's: a fixed order
    # each robot's part is exactly the transitions cut from its own stream alone: had
    # a transition run from one robot's frame into the other's, these would differ
    for i, r in enumerate(robot_ids(2)):
        lcfg = learning_config(robot_config(cfg, i, r))
        own = bottom_transitions(frames_of(out / "run.mcap", r, cfg.hal.period_s), lcfg.bottom)
        part = robot_of == i
        assert int(part.sum()) == len(own) > 0
        for f in own.FIELDS:
            got, want = pooled[f][part], getattr(own, f)
            w = want.shape[1] if want.ndim == 2 else None
            if w is not None:  # the pool is padded to the widest robot's width
                assert np.all(got[:, w:] == (-1 if f == "s2_at" else 0))
                got = got[:, :w]
            np.testing.assert_array_equal(got, want, err_msg=f"{r} {f}")


def test_same_seed_and_robots_give_the_same_pool(two: dict[str, Any], tmp_path: Path) -> None:
    """Reproducible: the run again with the same seed and N gathers the same pooled
    transitions (so the same layers are built from them), whatever order the two
    robots' messages reached the learner in."""
    _, res = learner_run(tmp_path)
    assert res.ok, res.exit_codes
    with np.load(two["out"] / "data0.npz") as a, np.load(tmp_path / "data0.npz") as b:
        assert a.files == b.files
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_dead_robot_is_stopped_and_the_other_goes_on(tmp_path: Path) -> None:
    cfg = load_config(seed=1)
    cfg.hal.lockstep_timeout_s = 3.0
    seconds, logs = 6.0, tmp_path / "run-logs"
    ticks = round(seconds / cfg.hal.period_s)
    result: dict[str, Any] = {}

    def go() -> None:
        result["res"] = run_stack(
            cfg, seconds=seconds, record=tmp_path / "run.mcap", progress=False, robots=2
        )

    t = threading.Thread(target=go)
    t.start()
    # once r1's hal is ticking, kill r1's vision (found by its config file's path)
    deadline = time.monotonic() + 90
    hal_log = logs / "hal-r1.log"
    while time.monotonic() < deadline:
        if hal_log.exists() and "running" in hal_log.read_text(errors="replace"):
            break
        time.sleep(0.1)
    time.sleep(1.0)
    pid = _pid_of("vision", str(logs / "run-config-r1.json"))
    assert pid is not None, "vision-r1 not found"
    os.kill(pid, signal.SIGKILL)
    t.join(120)
    res = result["res"]
    assert res.lost.keys() == {"r1"}
    assert res.robots["r0"] == ticks  # the other robot ran its whole time
    assert 0 < res.robots["r1"] < ticks
    assert res.exit_codes["vision-r1"] == -signal.SIGKILL
    assert res.exit_codes["hal-r0"] == res.exit_codes["hal-r1"] == 0
    assert not res.ok  # a peer failed: the run says so
    # r1's hal stopped its wheels and exited at once: its clock ends where it was lost
    clocks = Counter(
        m.topic for m in iter_decoded(tmp_path / "run.mcap") if m.topic.endswith("/clock")
    )
    assert clocks["strata/r0/clock"] == ticks
    assert clocks["strata/r1/clock"] <= res.robots["r1"] < ticks
    hal_r1 = (logs / "hal-r1.log").read_text(errors="replace")
    assert "signal 2, stopping" in hal_r1 and "strata-exit-report" in hal_r1


def _pid_of(node: str, config: str) -> int | None:
    """The pid of the ``strata node NODE`` process started with ``config``."""
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            argv = (p / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"node" in argv and node.encode() in argv and config.encode() in argv:
            return int(p.name)
    return None


def test_robot_ids_and_seeds() -> None:
    assert robot_ids(1) == ["r0"] and robot_ids(1, "bot") == ["bot"]
    assert robot_ids(3) == ["r0", "r1", "r2"]
    assert robot_seed(7, 0) == 7  # robot 0 runs the run's own seed
    seeds = [robot_seed(7, i) for i in range(1, 6)]
    assert len(set(seeds)) == 5 and 7 not in seeds
    assert seeds == [robot_seed(7, i) for i in range(1, 6)]  # the same every time
    assert all(0 <= s < 2**32 for s in seeds)
    cfg = load_config(seed=7)
    rc = robot_config(cfg, 2, "r2")
    assert (rc.robot.id, rc.seed, rc.learning.seed) == ("r2", robot_seed(7, 2), robot_seed(7, 2))
    assert cfg.robot.id == "r0" and cfg.seed == 7  # the run's own config is untouched


def test_how_many_robots_a_machine_holds() -> None:
    assert max_robots(cores=2) == 2 * ROBOTS_PER_CORE
    check_robots(1, cores=1)
    check_robots(ROBOTS_PER_CORE * 3, cores=3)
    for n in (0, -1, ROBOTS_PER_CORE * 2 + 1):
        with pytest.raises(StrataError):
            check_robots(n, cores=2)


@pytest.mark.parametrize(
    ("command", "n"),
    [("run", "0"), ("run", "-2"), ("run", "1000"), ("demo", "0"), ("demo", "1000")],
)
def test_bad_robot_counts_are_one_error_line(command: str, n: str, tmp_path: Path) -> None:
    extra = ["--explore", "1"] if command == "run" else ["--out", str(tmp_path / "demo")]
    p = subprocess.run(
        [sys.executable, "-m", "controller", command, "--robots", n, *extra],
        capture_output=True,
        text=True,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
        timeout=60,
    )
    assert p.returncode == 2, p.stderr
    lines = [x for x in p.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "error:" in lines[0] and "--robots" in lines[0], p.stderr
    assert not (tmp_path / "demo").exists()  # refused before anything ran


def test_pool_is_in_robot_order_whatever_the_arrival() -> None:
    from controller.learning.transitions import Transitions

    def tr(n: int, v: float) -> Transitions:
        z = np.zeros((n, 1))
        return Transitions(
            z.astype(np.int64),
            z + v,
            z.astype(np.int64),
            z + 1,
            z.astype(np.int64),
            z + 1,
            z.astype(np.int64),
            np.full(n, v),
        )

    a, b = tr(2, 0.1), tr(3, 0.2)
    got, robot_of = pool([("r0", a), ("r1", None), ("r2", b)])
    assert robot_of.tolist() == [0, 0, 2, 2, 2]
    np.testing.assert_array_equal(got.dt, [0.1, 0.1, 0.2, 0.2, 0.2])
    figs = pooled_figures(
        [
            ("r0", {"transitions": 2, "outcomes": {"reached": 1}}),
            ("r1", {"transitions": 3, "outcomes": {"reached": 2, "time": 1}}),
        ]
    )
    assert figs["transitions"] == 5 and figs["outcomes"] == {"reached": 3, "time": 1}
    assert figs["robots"]["r1"]["transitions"] == 3
