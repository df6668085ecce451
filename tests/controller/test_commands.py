"""The command tier: argparse in controller/commands only, one exit-code convention,
the learner's flags turned into the peer's options."""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.commands import build_parser, main
from controller.run import PACKAGE_ROOT, peer_env


def test_argparse_lives_in_the_commands_package_only() -> None:
    root = PACKAGE_ROOT / "controller"
    offenders = [
        str(p.relative_to(PACKAGE_ROOT))
        for p in root.rglob("*.py")
        if "commands" not in p.relative_to(root).parts
        and re.search(r"^\s*(import argparse|from argparse import)", p.read_text(), re.M)
    ]
    assert offenders == []


def test_usage_and_config_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:  # argparse's own usage error
        main(["demo", "--budget", "huge"])
    assert exc.value.code == 2
    capsys.readouterr()
    # a StrataError from below the commands: one line, code 2, no traceback
    assert main(["train", "--log", str(tmp_path / "none.mcap"), "-o", str(tmp_path / "h")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[-1].startswith("strata train: error: ") and "no such file" in err[-1], err
    assert not any("Traceback" in line for line in err)


@pytest.mark.parametrize(
    ("recorded", "says"),
    [
        ({"seed": 1, "robot": {"id": "r0"}}, "has no [hal] table"),
        ({"seed": 1}, "has no [hal] or [robot] table"),
        ({"hal": {"period_s": "fast"}, "robot": {"id": "r0"}}, "hal.period_s must be"),
    ],
)
def test_train_on_a_log_whose_config_lacks_a_table_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture, recorded: dict, says: str
) -> None:
    from controller.mcaplog.writer import LogWriter

    log = tmp_path / "odd.mcap"
    with LogWriter(log, config=recorded, seed=1, queue_size=0):
        pass  # a real log, its run record holding that config
    assert main(["train", "--log", str(log), "-o", str(tmp_path / "h")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[-1].startswith("strata train: error: ") and says in err[-1], err
    assert not any("Traceback" in line for line in err)


def test_run_flags_apply_only_when_given(tmp_path: Path) -> None:
    from controller.commands.run import run_config

    f = tmp_path / "robot.toml"
    f.write_text('[hal]\nbackend = "can"\n[can]\ninterface = "virtual"\nchannel = "bench"\n')
    cfg = run_config(build_parser().parse_args(["run", "--config", str(f)]))
    assert (cfg.hal.backend, cfg.can.interface, cfg.can.channel) == ("can", "virtual", "bench")
    assert cfg.can.emulate is False  # the file's, not the flag's
    args = build_parser().parse_args(
        ["run", "--config", str(f), "--backend", "sim", "--can-channel", "vcan1"]
    )
    cfg = run_config(args)
    assert (cfg.hal.backend, cfg.can.interface, cfg.can.channel) == ("sim", "virtual", "vcan1")
    cfg = run_config(build_parser().parse_args(["run", "--can-interface", "virtual"]))
    assert (cfg.hal.backend, cfg.can.interface, cfg.can.emulate) == ("sim", "virtual", True)
    cfg = run_config(build_parser().parse_args(["run"]))
    assert (cfg.hal.backend, cfg.can.interface) == ("sim", "socketcan")  # the defaults


def test_ctrl_c_exits_130_and_stops_the_peers(tmp_path: Path) -> None:
    """SIGINT to the whole process group, as a terminal sends it: every peer stops, the
    log is finished, one line says so, exit 130, nothing of the group is left."""
    rec = tmp_path / "int.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "controller", "run", "--explore", "600", "-q", "--seed", "2"]
        + ["--record", str(rec)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
        start_new_session=True,  # its own process group, like a shell's foreground job
    )
    deadline = time.monotonic() + 60
    hal_log = tmp_path / "int-logs" / "hal.log"
    while time.monotonic() < deadline and "ticks of" not in _read(hal_log):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    time.sleep(1.0)  # ticking
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=90)
    assert proc.returncode == 130, err
    lines = [ln for ln in err.splitlines() if not ln.startswith("strata run: backend")]
    assert len(lines) == 1 and lines[0].startswith("strata run: stopped by Ctrl-C"), err
    assert "finished" in lines[0]
    with pytest.raises(ProcessLookupError):  # every peer of the group has exited
        os.killpg(proc.pid, 0)
    from controller.mcaplog.info import describe

    info = describe(rec)
    assert info.finished and info.message_count > 0


def _read(p: Path) -> str:
    try:
        return p.read_text(errors="replace")
    except OSError:
        return ""


def _learner_dests() -> set[str]:
    node = build_parser()._subparsers._group_actions[0].choices["node"]  # type: ignore[union-attr]
    group = next(g for g in node._action_groups if g.title == "learner")
    return {a.dest for a in group._group_actions}


def test_learner_flags_become_the_learner_options() -> None:
    from controller.peers import learner_peer

    if not hasattr(learner_peer, "LearnerOptions"):
        pytest.skip("controller.peers.learner_peer.LearnerOptions comes with the peers branch")
    from controller.commands.node import learner_options

    fields = {f.name for f in dataclasses.fields(learner_peer.LearnerOptions)}
    assert _learner_dests() == fields
    args = build_parser().parse_args(
        ["node", "learner", "--mode", "task", "--target", "near", "--start", "1,2,0.5"]
    )
    opts = learner_options(args)
    assert (opts.mode, opts.target, opts.start, opts.max_passes) == ("task", "near", "1,2,0.5", 5)


def test_learner_flags_are_the_old_ones() -> None:
    """The flags strata run and the demo pass to the learner (their dest names are the
    LearnerOptions fields)."""
    assert _learner_dests() == {
        "mode",
        "level",
        "hierarchy",
        "data_out",
        "build_level",
        "build_data",
        "max_passes",
        "targets",
        "target",
        "start",
        "wait_recorder",
        "vision_timeout",
        "goal_lost_s",  # issue 15: the task's stop when the goal is lost too long
        "explore_seed",  # issue 15: each upper-exploration run its own draws
    }


def _strata(args: list[str], tmp: Path, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "controller", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**peer_env(), "TMPDIR": str(tmp)},
        cwd=PACKAGE_ROOT,
    )


def test_version_help_and_one_line_usage_errors(tmp_path: Path) -> None:
    from importlib.metadata import version

    out = _strata(["--version"], tmp_path)
    assert out.returncode == 0 and out.stdout.strip().startswith(f"strata {version('strata')}")
    top = _strata(["--help"], tmp_path).stdout
    assert "robot controller for robot learning" in top and "exit codes: 0 done" in top
    assert "``" not in top
    run_help = _strata(["run", "--help"], tmp_path).stdout
    assert "sim: the PyBullet simulator" in " ".join(run_help.split())  # --backend has help
    for bad in (
        ["run", "--explore", "-5"],
        ["run", "--explore", "nan"],
        ["run", "--seed", "-1"],
        ["demo", "--seed", "x"],
        ["evaluate", "--hierarchy", "h.npz", "--starts", "0"],
        ["train-sim", "--minutes", "0", "-o", "h.npz"],
        ["train-sim", "--refine-minutes", "-1", "-o", "h.npz"],
        ["demo", "--refine-s", "abc"],
        ["log", "replay", "f.mcap", "--rate", "0"],
        ["node", "hal", "--ticks", "0"],
    ):
        r = _strata(bad, tmp_path)
        assert r.returncode == 2, (bad, r.stderr)
        assert r.stderr.count("\n") == 1 and ": error: argument" in r.stderr, (bad, r.stderr)


def test_run_without_record_removes_its_temporary_folder(tmp_path: Path) -> None:
    ok = _strata(["run", "--explore", "1", "-q"], tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert list(tmp_path.glob("strata-*")) == [] and "peer logs" not in ok.stderr


@pytest.mark.slow  # ~20 s under load: the peers are stopped after the hal fails
def test_run_keeps_the_peer_logs_when_a_peer_failed(tmp_path: Path) -> None:
    bad = _strata(
        ["run", "--backend", "can", "--can-channel", "strata-nosuch7", "--explore", "1", "-q"],
        tmp_path,
    )
    assert bad.returncode == 1, bad.stderr
    kept = list(tmp_path.glob("strata-*"))
    assert len(kept) == 1 and (kept[0] / "hal.log").exists()
    assert f"peer logs kept in {kept[0]}" in bad.stderr.splitlines()[-1]
