"""A hal that stops ticking (SIGSTOP) is reported by ``strata run`` within seconds,
and its recovery (SIGCONT) too: a real ``strata run`` with its real peer processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from controller.run import peer_env
from tests.util import wait_until

ROOT = Path(__file__).resolve().parents[2]


def _hal_pid(parent: int) -> int | None:
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == parent and b"node" in cmd and b"hal" in cmd:
            return int(d.name)
    return None


@pytest.mark.slow  # a whole strata run (about 35 s on 2 loaded cores): the real supervisor
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds the hal's pid in /proc")
def test_strata_run_reports_a_frozen_hal(tmp_path: Path) -> None:
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "controller",
            "run",
            "--backend",
            "sim",
            "--explore",
            "20",
            "--record",
            str(tmp_path / "run.mcap"),
        ],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        env=peer_env(),
        cwd=tmp_path,
    )
    lines: list[tuple[float, str]] = []

    def read() -> None:
        assert run.stderr is not None
        for raw in run.stderr:
            lines.append((time.monotonic(), raw.decode(errors="replace")))

    threading.Thread(target=read, daemon=True).start()
    hal = None
    try:
        assert wait_until(lambda: _hal_pid(run.pid) is not None, 60)
        hal = _hal_pid(run.pid)
        assert hal is not None
        hal_log = tmp_path / "run-logs" / "hal.log"
        assert wait_until(lambda: hal_log.is_file() and "running" in hal_log.read_text(), 60)
        time.sleep(1.0)  # ticking
        os.kill(hal, signal.SIGSTOP)
        t_stop = time.monotonic()
        assert wait_until(lambda: any("has not ticked" in ln for _, ln in lines), 15)
        seen = next(t for t, ln in lines if "has not ticked" in ln)
        os.kill(hal, signal.SIGCONT)
        assert wait_until(lambda: any("ticking again" in ln for _, ln in lines), 15)
    finally:
        if hal is not None:
            os.kill(hal, signal.SIGCONT)
        run.send_signal(signal.SIGINT)
        run.wait(timeout=60)
    assert seen - t_stop < 5.0, seen - t_stop
