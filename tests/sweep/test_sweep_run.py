"""The sweep's engine on real parts: the same JSON (but wall times) in one process, on
a LocalCluster and on a real scheduler with two worker processes on loopback, one of
them SIGKILLed mid-sweep; a resumed sweep redoes only what its cache lacks."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from controller.sweep import engine, report
from controller.sweep.tasks import code_version
from tests.sweep.conftest import free_port


def _doc(run: dict[str, Any], trains: Any, eps: Any, st: Any) -> dict[str, Any]:
    doc = report.build_doc(
        run["sc"], run["plan"], trains, eps, {**st.__dict__, "where": "x"}, code_version()
    )
    return report.strip_wall(doc)


SLOW = pytest.mark.slow  # reason: starts Dask worker processes (each imports PyBullet, numpy,
# OpenCV) and retrains the tiny hierarchy in one: 18 s (LocalCluster) and 29 s (kill) at a load
# average of 8 on 2 shared cores, 108 s and 57 s at a load of 35 (measured)


@SLOW
def test_local_cluster_gives_the_same_json(serial_run: dict[str, Any], tmp_path: Path) -> None:
    client, cluster = engine.connect(None, 2)
    try:
        trains, eps, st = engine.run_plan(
            serial_run["plan"], engine.Cache(tmp_path), client=client, progress=False
        )
    finally:
        client.close()
        cluster.close()
    assert st.computed_trainings == 1 and st.computed_episodes == 6
    assert _doc(serial_run, trains, eps, st) == serial_run["doc"]
    # the hierarchy file itself, byte for byte
    k = next(iter(serial_run["plan"].trainings))
    assert (tmp_path / "train" / f"{k}.npz").read_bytes() == (
        serial_run["cache"] / "train" / f"{k}.npz"
    ).read_bytes()


def test_resume_redoes_only_missing_work(serial_run: dict[str, Any], tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    shutil.copytree(serial_run["cache"], cache)
    gone = sorted((cache / "episodes").glob("*.json"))[:2]
    for p in gone:
        p.unlink()
    trains, eps, st = engine.run_plan(serial_run["plan"], engine.Cache(cache), progress=False)
    assert (st.computed_trainings, st.computed_episodes) == (0, 2)
    assert (st.cached_trainings, st.cached_episodes) == (1, 4)
    assert _doc(serial_run, trains, eps, st) == serial_run["doc"]
    # and once more: nothing to do
    _, _, st2 = engine.run_plan(serial_run["plan"], engine.Cache(cache), progress=False)
    assert st2.computed_trainings == st2.computed_episodes == 0


def _wait_workers(client: Any, n: int, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while len(client.scheduler_info()["workers"]) < n:
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"{n} workers did not join in {timeout} s")
        time.sleep(0.2)


@SLOW
@pytest.mark.timeout(300)
def test_sigkill_a_worker_mid_sweep(serial_run: dict[str, Any], tmp_path: Path) -> None:
    from distributed import Client

    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [
        subprocess.Popen(
            [
                *dask,
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--no-dashboard",
                "--dashboard-address",
                "127.0.0.1:0",
            ],
            env=env,
            stderr=subprocess.DEVNULL,
        )
    ]
    worker = [
        sys.executable,
        "-m",
        "distributed.cli.dask_worker",
        addr,
        "--nthreads",
        "1",
        "--nworkers",
        "1",
        "--no-dashboard",
        "--no-nanny",
        "--dashboard-address",
        "127.0.0.1:0",
        "--host",
        "127.0.0.1",
    ]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen(worker, env=env, stderr=subprocess.DEVNULL))
        client = Client(addr, timeout="30s")
        try:
            _wait_workers(client, 2)
            killed: list[int] = []

            def on_result(kind: str, res: dict[str, Any]) -> None:
                # after the first episode, kill a worker that is running one now
                if kind == "episode" and not killed:
                    busy = {w for w, ts in client.processing().items() if ts}
                    pids = client.run(os.getpid, workers=list(busy) or None)
                    pid = next(iter(pids.values()))
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)

            trains, eps, st = engine.run_plan(
                serial_run["plan"],
                engine.Cache(tmp_path),
                client=client,
                progress=False,
                on_result=on_result,
            )
        finally:
            client.close()
        assert killed and any(p.pid == killed[0] and p.wait(10) == -signal.SIGKILL for p in procs)
        assert st.computed_episodes == 6
        assert _doc(serial_run, trains, eps, st) == serial_run["doc"]
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


def test_a_worker_on_other_code_is_one_line(
    serial_run: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from hal.errors import StrataError

    cache = tmp_path / "cache"
    shutil.copytree(serial_run["cache"], cache)
    next((cache / "episodes").glob("*.json")).unlink()
    monkeypatch.setattr(engine, "code_version", lambda: "0123456789abcdef")
    with pytest.raises(StrataError) as ei:
        engine.run_plan(serial_run["plan"], engine.Cache(cache), progress=False)
    assert "code version" in str(ei.value) and "\n" not in str(ei.value)
