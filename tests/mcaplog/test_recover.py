"""strata log recover: a writer SIGKILLed mid-run, a torn last chunk, a damaged chunk."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from controller.mcaplog.errors import LogFileError, LogFormatError, LogTruncatedError
from controller.mcaplog.info import describe
from controller.mcaplog.reader import iter_raw, run_metadata
from controller.mcaplog.recover import recover
from controller.mcaplog.writer import LogWriter
from tests.mcaplog._child_writer import payload

ROOT = Path(__file__).resolve().parents[2]


def _sizes(i: int) -> int:
    # The child writes two 30 kB images then one 64 B odometry message per tick.
    return 64 if i % 3 == 2 else 30_000


def test_sigkilled_writer_recovers_exactly_the_flushed_messages(tmp_path: Path) -> None:
    log = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-m", "tests.mcaplog._child_writer", str(log), "kill"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None
    flushed = []
    try:
        for line in child.stdout:
            word, n = line.split()
            if word == "flushed":
                flushed.append(int(n))
            else:
                pending = int(n)
                break
        child.send_signal(signal.SIGKILL)
    finally:
        child.wait(10)
    assert child.returncode == -signal.SIGKILL
    assert flushed == [60, 165, 198]  # 3 messages a tick, batches of 20, 35 and 11 ticks
    assert pending == 198 + 27

    # What a killed writer leaves: no footer; the seeking path has nothing to offer.
    with pytest.raises(LogTruncatedError) as err:
        describe(log)
    assert err.value.partial.message_count == 198  # type: ignore[attr-defined]
    assert _stream_reader_count(log) == 198
    with pytest.raises(LogTruncatedError):
        list(iter_raw(log))

    out = tmp_path / "fixed.mcap"
    report = recover(log, out)
    assert report.messages_recovered == 198
    assert report.chunks_recovered == 3
    assert report.chunks_lost == 0 and report.messages_without_channel == 0
    assert not report.source_finished
    msgs = list(iter_raw(out))
    assert [m.sequence for m in msgs] == list(range(198))
    for m in msgs:
        assert m.data == payload(m.sequence, _sizes(m.sequence))
        assert m.log_time_ns == m.publish_time_ns == 1_000_000 * m.sequence
    assert {m.topic for m in msgs} == {"strata/camera/front", "strata/odometry"}
    assert {m.schema_name for m in msgs} == {"foxglove.RawImage", "strata.Odometry"}
    run = run_metadata(out)
    assert run["seed"] == 7 and run["config"] == {"mode": "kill"}
    info = describe(out)
    assert info.finished and info.channel_counts() == {1: 132, 2: 66}


def _stream_reader_count(path: Path) -> int:
    """Messages the mcap library's own streaming reader yields before the file breaks."""
    n = 0
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                n += isinstance(record, Message)
        except Exception:  # noqa: BLE001 - the torn end of the file, expected here
            pass
    return n


def test_sigkill_at_an_arbitrary_moment(tmp_path: Path) -> None:
    base = tmp_path / "free.mcap"
    log = Path(str(base) + ".run.mcap")
    child = subprocess.Popen(
        [sys.executable, "-m", "tests.mcaplog._child_writer", str(base), "run"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None
    last_reported = 0
    try:
        assert child.stdout.readline().strip() == "ready"
        for line in child.stdout:
            last_reported = int(line.split()[1])
            if last_reported >= 300:
                break
        time.sleep(0.137)  # keep writing a while after the last report we read
        child.send_signal(signal.SIGKILL)
    finally:
        child.wait(10)
    report = recover(log, tmp_path / "out.mcap")
    k = report.messages_recovered
    # Everything the writer had reported on disk is back, and exactly what the mcap
    # library's streaming reader finds in the complete chunks: no more, no less.
    assert k >= last_reported >= 300
    assert k == _stream_reader_count(log)
    msgs = list(iter_raw(tmp_path / "out.mcap"))
    assert [m.sequence for m in msgs] == list(range(k))
    assert all(m.data == payload(m.sequence, _sizes(m.sequence)) for m in msgs)


def _finished_log(path: Path, n: int, chunk_size: int) -> None:
    with LogWriter(path, chunk_size=chunk_size, queue_size=0, seed=1) as w:
        ch = w.add_channel("t", "S", "protobuf", b"s", "protobuf")
        for i in range(n):
            w.write(ch, payload(i, 1000 + (i % 7) * 300), i, i, i)


def _chunk_ends(path: Path) -> list[tuple[int, int, int]]:
    """(start, end offset, message count) of each chunk, from the finished file's index."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        out = []
        for ci in summary.chunk_indexes:
            count = sum(
                1
                for _ in reader.iter_messages(
                    starting_at=ci.message_start_time, ending_at=ci.message_end_time
                )
            )
            out.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, count))
        return out


def test_torn_last_chunk_loses_only_that_chunk(tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    _finished_log(full, 600, 50_000)
    chunks = _chunk_ends(full)
    assert len(chunks) >= 5 and sum(c[2] for c in chunks) == 600
    # Cut the file in the middle of its fourth chunk, as a crash mid-write would.
    start, end, _ = chunks[3]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: (start + end) // 2])
    report = recover(cut, tmp_path / "out.mcap")
    expected = sum(c[2] for c in chunks[:3])
    assert report.messages_recovered == expected
    assert report.bytes_lost_at_end > 0
    assert [m.sequence for m in iter_raw(tmp_path / "out.mcap")] == list(range(expected))


def test_damaged_chunk_is_skipped_and_counted(tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    _finished_log(full, 600, 50_000)
    chunks = _chunk_ends(full)
    data = bytearray(full.read_bytes())
    start, end, lost = chunks[2]
    data[end - 100] ^= 0xFF  # inside the compressed data of chunk 2
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    report = recover(bad, tmp_path / "out.mcap")
    assert report.chunks_lost == 1
    assert report.messages_recovered == 600 - lost
    assert report.source_finished


def test_recover_refuses_bad_input(tmp_path: Path) -> None:
    with pytest.raises(LogFileError):
        recover(tmp_path / "missing.mcap", tmp_path / "o.mcap")
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(LogFormatError):
        recover(tmp_path / "x.txt", tmp_path / "o.mcap")
    _finished_log(tmp_path / "a.mcap", 10, 50_000)
    with pytest.raises(LogFileError):
        recover(tmp_path / "a.mcap", tmp_path / "a.mcap")


def test_recover_cli(tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    _finished_log(full, 100, 20_000)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:-500])
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "controller.mcaplog",
            "recover",
            str(cut),
            "-o",
            str(tmp_path / "o.mcap"),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert "recovered 100 messages" in r.stdout
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "controller.mcaplog",
            "recover",
            str(tmp_path),
            "-o",
            str(tmp_path / "o2.mcap"),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr  # usage: not a file
    assert r.stderr.count("\n") == 1 and "is a directory" in r.stderr
