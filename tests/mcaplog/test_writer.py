"""LogWriter: bytes in = bytes out, bounded chunks, metadata, threads, drops, signals."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from controller.mcaplog.errors import LogFileError
from controller.mcaplog.reader import iter_raw, run_metadata
from controller.mcaplog.writer import LogUsageError, LogWriter
from tests.mcaplog._child_writer import payload

ROOT = Path(__file__).resolve().parents[2]


def _summary(path: Path):  # noqa: ANN202
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None
    return s


def test_roundtrip_bytes_times_metadata_and_schema_dedup(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    cfg = {"sim": {"rate_hz": 150}, "seed": 42}
    with LogWriter(log, chunk_size=200_000, config=cfg, seed=42) as w:
        a = w.add_channel(
            "strata/camera/front", "foxglove.RawImage", "protobuf", b"fds", "protobuf"
        )
        b = w.add_channel("strata/camera/omni", "foxglove.RawImage", "protobuf", b"fds", "protobuf")
        c = w.add_channel("strata/odometry", "strata.Odometry", "protobuf", b"fds2", "protobuf")
        assert (
            w.add_channel(
                "strata/camera/front", "foxglove.RawImage", "protobuf", b"fds", "protobuf"
            )
            == a
        )
        sent = []
        for i in range(300):
            ch = (a, b, c)[i % 3]
            data = payload(i, 40_000 if ch != c else 48)
            t = 1_700_000_000_000_000_000 + i * 6_666_667
            assert w.write(ch, data, t, t - 1000, i)
            sent.append((ch, data, t, t - 1000, i))
    s = _summary(log)
    assert len(s.schemas) == 2  # the image schema is stored once for both cameras
    assert s.statistics.message_count == 300
    # Chunks are bounded: at most chunk_size plus the one message that crossed it.
    assert len(s.chunk_indexes) >= 20
    assert all(ci.compression == "zstd" for ci in s.chunk_indexes)
    assert max(ci.uncompressed_size for ci in s.chunk_indexes) < 200_000 + 41_000 + 500
    got = [
        (m.channel_id, m.data, m.log_time_ns, m.publish_time_ns, m.sequence) for m in iter_raw(log)
    ]
    assert got == sent
    run = run_metadata(log)
    assert run["config"] == cfg and run["seed"] == 42
    assert run["software_version"].startswith("0.1.0")


def test_concurrent_writers_lose_nothing(tmp_path: Path) -> None:
    log = tmp_path / "threads.mcap"
    with LogWriter(log, chunk_size=100_000, queue_size=20_000) as w:
        chans = [w.add_channel(f"strata/t{k}", "S", "protobuf", b"s", "protobuf") for k in range(4)]

        def run(k: int) -> None:
            for i in range(2000):
                w.write(chans[k], payload(i, 200), i, i, i)

        threads = [threading.Thread(target=run, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        st = w.flush()
        assert st.messages_dropped == 0 and st.messages_flushed == 8000
    seqs: dict[str, list[int]] = {}
    for m in iter_raw(log):
        assert m.data == payload(m.sequence, 200)
        seqs.setdefault(m.topic, []).append(m.sequence)
    assert {t: sorted(v) for t, v in seqs.items()} == {
        f"strata/t{k}": list(range(2000)) for k in range(4)
    }


def test_full_queue_drops_and_counts(tmp_path: Path) -> None:
    log = tmp_path / "drops.mcap"
    w = LogWriter(log, queue_size=10)
    ch = w.add_channel("t", "", "", b"", "raw")
    w._lock.acquire()  # a stalled disk: the writer thread cannot write
    try:
        accepted = sum(w.write(ch, b"x" * 10, i, i, i) for i in range(50))
        st = w.stats()
    finally:
        w._lock.release()
    assert 10 <= accepted < 50
    assert st.messages_dropped == 50 - accepted == st.dropped_by_channel[ch]
    final = w.close()
    assert final.messages_flushed == accepted
    assert sum(1 for _ in iter_raw(log)) == accepted
    assert not w.write(ch, b"late", 1, 1, 1)  # after close: refused, counted
    assert w.stats().dropped_after_close == 1


def test_queue_bytes_bound(tmp_path: Path) -> None:
    w = LogWriter(tmp_path / "b.mcap", queue_size=1000, queue_max_bytes=100_000)
    ch = w.add_channel("t", "", "", b"", "raw")
    w._lock.acquire()
    try:
        accepted = sum(w.write(ch, bytes(30_000), i, i, i) for i in range(20))
    finally:
        w._lock.release()
    # At most 3 payloads of 30 kB wait in the queue (plus the one the thread holds).
    assert 3 <= accepted <= 7
    assert w.close().messages_flushed == accepted


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 128 + 15), (signal.SIGINT, 130)])
def test_signal_finishes_the_file(tmp_path: Path, sig: signal.Signals, code: int) -> None:
    log = tmp_path / "sig.mcap"
    child = subprocess.Popen(
        [sys.executable, "-m", "tests.mcaplog._child_writer", str(log), "signal"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None
    assert child.stdout.readline().strip() == "ready"
    time.sleep(0.3)
    child.send_signal(sig)
    out, _ = child.communicate(timeout=20)
    assert child.returncode == code
    accepted = int(out.split()[-1])
    assert accepted > 0
    s = _summary(log)  # the footer and summary are there
    assert s.statistics.message_count == accepted
    assert sum(1 for _ in iter_raw(log)) == accepted


def test_bad_arguments_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(LogFileError, match="cannot create"):
        LogWriter(tmp_path / "no" / "such" / "dir.mcap")
    with pytest.raises(LogUsageError):
        LogWriter(tmp_path / "a.mcap", compression="gzip")
    with LogWriter(tmp_path / "b.mcap", queue_size=0) as w:
        ch = w.add_channel("t", "", "", b"", "raw")
        with pytest.raises(LogUsageError, match="unknown channel"):
            w.write(ch + 5, b"x", 0, 0)
        with pytest.raises(LogUsageError, match="integer"):
            w.write(ch, b"x", 1.5, 0)  # type: ignore[arg-type]
        with pytest.raises(LogUsageError):
            w.write(ch, b"x", -1, 0)
