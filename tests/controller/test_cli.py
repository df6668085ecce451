"""The strata command as a user runs it: strata run, strata doctor on a live run."""

from __future__ import annotations

import io
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from controller.config import load_config
from controller.doctor import DoctorOptions, doctor
from controller.run import PACKAGE_ROOT, bus_file, peer_env, run_stack


def test_strata_run_records_and_says_where(tmp_path: Path) -> None:
    rec = tmp_path / "first.mcap"
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "controller",
            "run",
            "--explore",
            "3",
            "--record",
            str(rec),
            "--seed",
            "5",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
    )
    assert out.returncode == 0, out.stderr
    assert f"log: {rec}" in out.stdout
    assert "seed 5" in out.stderr and "90/90 ticks" in out.stderr  # progress shown
    info = subprocess.run(
        [sys.executable, "-m", "controller", "log", "info", str(rec)],
        capture_output=True,
        text=True,
        timeout=60,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
    )
    assert info.returncode == 0 and "strata/r0/wheels/command" in info.stdout
    assert "robot time (simulated): 3.000 s robot" in info.stdout, info.stdout
    check_robot_time(rec)


def check_robot_time(rec: Path) -> None:
    """A simulated run's log spans its robot time: 90 ticks are 3 s whatever the wall
    time was; tick k's messages are at k periods; the wall times are kept beside."""
    from controller.mcaplog.info import describe
    from controller.mcaplog.reader import iter_raw, read_metadata, wall_times

    info = describe(rec)
    assert info.time_base == "robot"
    assert info.duration_s == pytest.approx(3.0, abs=1e-6)
    rates = {c.topic.split("/", 2)[2]: c.rate_hz for c in info.channels}
    assert rates["clock"] == pytest.approx(30.0, abs=0.01)
    assert rates["camera/wide/image"] == pytest.approx(30.0, abs=0.01)
    assert info.wall_duration_s is not None and 0 < info.wall_duration_s < 60
    period_ns = 1e9 / 30
    walls = wall_times(rec)
    n = 0
    for m in iter_raw(rec):
        topic = m.topic.split("/", 2)[2]
        if topic in ("camera/wide/image", "wheels/command", "wheels/state", "clock"):
            assert (
                m.log_time_ns == m.publish_time_ns == pytest.approx(m.sequence * period_ns, abs=1)
            )
            wall_log, wall_pub = walls[(m.topic, m.sequence)]
            assert wall_log > 1.7e18 and wall_pub > 1.7e18 and wall_log >= wall_pub - 10**8
            n += 1
    assert n == 4 * 90
    meta = read_metadata(rec)
    assert meta["strata.run"]["time_base"] == "robot" == meta["strata.time"]["time_base"]


def test_bad_config_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[hal]\nno_such_key = 1\n")
    out = subprocess.run(
        [sys.executable, "-m", "controller", "run", "--config", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
    )
    assert out.returncode == 2
    assert "unknown setting hal.no_such_key" in out.stderr and "Traceback" not in out.stderr


def test_doctor_and_rearm_on_a_live_run(tmp_path: Path) -> None:
    cfg = load_config(seed=1)
    cfg.robot.id = "doc"
    t = threading.Thread(
        target=run_stack,
        args=(cfg,),
        daemon=True,
        kwargs={"seconds": 40.0, "record": None, "progress": False, "log_dir": tmp_path / "logs"},
    )
    t.start()
    deadline = time.monotonic() + 30
    while not bus_file("doc").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    # peers up and ticking (under load their start-up alone can take longer than 3 s)
    hal_log = tmp_path / "logs" / "hal.log"
    while time.monotonic() < deadline + 60 and "ticks of" not in (
        hal_log.read_text(errors="replace") if hal_log.exists() else ""
    ):
        time.sleep(0.2)
    time.sleep(1.0)
    out = io.StringIO()
    assert doctor(cfg, DoctorOptions(seconds=1.0), out=out) == 0
    text = out.getvalue()
    rearm = subprocess.run(
        [sys.executable, "-m", "controller", "rearm", "--robot", "doc"],
        capture_output=True,
        text=True,
        timeout=30,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
    )
    t.join(timeout=60)
    assert rearm.returncode == 0 and "drive: ready" in rearm.stdout, rearm.stderr
    assert "bus: reachable" in text
    for peer in ("hal", "vision", "explorer"):
        assert f"doc  {peer}" in text.replace("   ", " "), text
    line = next(ln for ln in text.splitlines() if "strata/doc/camera/wide/image" in ln)
    assert float(line.split()[3]) > 10  # Hz


def test_doctor_without_a_run_says_what_to_do() -> None:
    cfg = load_config()
    cfg.robot.id = "nobody-here"
    out = io.StringIO()
    assert doctor(cfg, DoctorOptions(seconds=0.1), out=out) == 1
    assert "--connect" in out.getvalue()
