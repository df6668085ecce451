"""The strata command as a user runs it: strata run, strata doctor on a live run."""

from __future__ import annotations

import io
import subprocess
import sys
import threading
import time
from pathlib import Path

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
            "2",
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
    assert "seed 5" in out.stderr and "60/60 ticks" in out.stderr  # progress shown
    info = subprocess.run(
        [sys.executable, "-m", "controller", "log", "info", str(rec)],
        capture_output=True,
        text=True,
        timeout=60,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
    )
    assert info.returncode == 0 and "strata/r0/wheels/command" in info.stdout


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
    time.sleep(3.0)  # peers up and ticking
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
