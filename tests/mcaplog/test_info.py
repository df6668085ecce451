"""strata log info: every conformance file, a ROS 2-style bag, and bad files."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.writer import CompressionType, Writer

from controller.mcaplog.cli import main
from controller.mcaplog.errors import LogFileError, LogFormatError, LogTruncatedError
from controller.mcaplog.info import describe
from controller.mcaplog.writer import LogWriter
from tests.mcaplog.conformance import expected_counts, materialize

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def conformance(tmp_path_factory: pytest.TempPathFactory) -> list:
    return materialize(tmp_path_factory.mktemp("conformance"))


def test_conformance_files_are_the_genuine_ones(conformance: list) -> None:
    # 416 files; the 208 without "pad" rebuild byte for byte (sha256 of the LFS pointer).
    assert len(conformance) == 416
    assert all(match for path, _, match in conformance if "-pad" not in path.name)
    assert sum(1 for _, _, match in conformance if match) >= 208


@pytest.mark.parametrize("scan_all", [False, True])
def test_info_agrees_with_every_conformance_json(conformance: list, scan_all: bool) -> None:
    sources = set()
    for path, spec, _ in conformance:
        info = describe(path, scan_all=scan_all)
        got = {cid: n for cid, n in info.channel_counts().items() if n}
        assert got == expected_counts(spec), path.name
        names = [dict(r["fields"])["name"] for r in spec["records"] if r["type"] == "Metadata"]
        assert info.metadata == names, path.name
        atts = [dict(r["fields"])["name"] for r in spec["records"] if r["type"] == "Attachment"]
        assert [a.name for a in info.attachments] == atts, path.name
        assert info.finished
        assert info.has_summary == any(
            r["type"] == "Footer" and dict(r["fields"])["summary_start"] != "0"
            for r in spec["records"]
        )
        sources.add(info.source)
    assert sources == ({"scan"} if scan_all else {"scan", "summary"})


def test_padded_records_are_skipped(tmp_path: Path) -> None:
    # Readers must ignore bytes a newer writer appends to a record: pad every record of
    # an unchunked file without summary (no offsets to fix) by 5 bytes.
    w_path = tmp_path / "plain.mcap"
    with open(w_path, "wb") as f:
        w = Writer(
            f,
            use_chunking=False,
            use_summary_offsets=False,
            use_statistics=False,
            repeat_channels=False,
            repeat_schemas=False,
        )
        w.start("", "")
        ch = w.register_channel("a", "raw", 0)
        for i in range(7):
            w.add_message(ch, i, b"abc", i, i)
        w.finish()
    data = w_path.read_bytes()
    out, pos = bytearray(data[:8]), 8
    while pos < len(data) - 8:
        op = data[pos]
        (n,) = struct.unpack_from("<Q", data, pos + 1)
        body = data[pos + 9 : pos + 9 + n]
        if op == 0x02:  # the footer stays exact
            out += data[pos : pos + 9 + n]
        else:
            out += bytes([op]) + struct.pack("<Q", n + 5) + body + b"\x00" * 5
        pos += 9 + n
    out += data[-8:]
    padded = tmp_path / "padded.mcap"
    padded.write_bytes(bytes(out))
    assert describe(padded).channel_counts() == {1: 7}


def test_ros2_style_bag(tmp_path: Path) -> None:
    # No ROS 2 install here: this is written the way rosbag2_storage_mcap writes
    # (profile ros2, ros2msg schemas, cdr messages, lz4 chunks, a rosbag2 metadata record).
    bag = tmp_path / "bag_0.mcap"
    with open(bag, "wb") as f:
        w = Writer(f, compression=CompressionType.LZ4, chunk_size=4096)
        w.start("ros2", "libmcap 1.1.0")
        s = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        ch = w.register_channel("/chatter", "cdr", s, {"offered_qos_profiles": ""})
        s2 = w.register_schema("sensor_msgs/msg/Imu", "ros2msg", b"...")
        ch2 = w.register_channel("/imu", "cdr", s2)
        for i in range(100):
            w.add_message(ch, 10**9 + i * 10**8, b"\x00\x01\x00\x00" + b"hi" * 20, 0, i)
            w.add_message(ch2, 10**9 + i * 10**8, b"\x00\x01\x00\x00" + bytes(300), 0, i)
        w.add_metadata("rosbag2", {"serialized_metadata": "version: 8"})
        w.finish()
    info = describe(bag)
    assert info.profile == "ros2" and info.compressions == ["lz4"]
    assert [
        (c.topic, c.schema_name, c.schema_encoding, c.message_encoding, c.message_count)
        for c in info.channels
    ] == [
        ("/chatter", "std_msgs/msg/String", "ros2msg", "cdr", 100),
        ("/imu", "sensor_msgs/msg/Imu", "ros2msg", "cdr", 100),
    ]
    assert info.duration_s == pytest.approx(9.9)
    assert info.channels[0].rate_hz == pytest.approx(100 / 9.9)
    assert describe(bag, scan_all=True).channel_counts() == info.channel_counts()
    assert info.metadata == ["rosbag2"]


def test_damaged_summary_falls_back_to_the_data(tmp_path: Path) -> None:
    log = tmp_path / "ours.mcap"
    with LogWriter(log, chunk_size=5000) as w:
        ch = w.add_channel("t", "", "", b"", "raw")
        for i in range(300):
            w.write(ch, bytes(100), i, i, i)
    data = bytearray(log.read_bytes())
    data[-60] ^= 0xFF  # inside the summary section: its CRC no longer matches
    bad = tmp_path / "bad_summary.mcap"
    bad.write_bytes(bytes(data))
    info = describe(bad)
    assert info.source == "scan" and info.channel_counts() == {1: 300}
    assert any("CRC" in n for n in info.notes)


def _run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "controller.mcaplog", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_cli_text_and_json(tmp_path: Path) -> None:
    log = tmp_path / "ours.mcap"
    with LogWriter(log, seed=3) as w:
        ch = w.add_channel("strata/odometry", "strata.Odometry", "protobuf", b"x", "protobuf")
        for i in range(151):
            w.write(ch, b"m", i * 10_000_000, i * 10_000_000, i)
    r = _run_cli("info", str(log))
    assert r.returncode == 0 and r.stderr == ""
    assert "strata/odometry" in r.stdout and "151" in r.stdout and "100.67" in r.stdout
    assert "metadata:    1: strata.run" in r.stdout
    r = _run_cli("info", "--json", str(log))
    d = json.loads(r.stdout)
    assert d["message_count"] == 151 and d["duration_s"] == pytest.approx(1.5)
    assert d["finished"] and d["has_summary"]


def test_bad_files_give_one_line_errors(tmp_path: Path) -> None:
    log = tmp_path / "ours.mcap"
    with LogWriter(log, chunk_size=2000) as w:
        ch = w.add_channel("t", "", "", b"", "raw")
        for i in range(100):
            w.write(ch, bytes(100), i, i, i)
    data = log.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "text.mcap").write_text("not an mcap file at all\n")
    (tmp_path / "magic_only.mcap").write_bytes(data[:8])
    garbage = bytearray(data)
    garbage[8:40] = b"\xff" * 32  # a header record with an absurd length
    (tmp_path / "garbage.mcap").write_bytes(bytes(garbage))
    cases = {
        "cut.mcap": "truncated",
        "empty.mcap": "truncated",
        "text.mcap": "not an MCAP",
        "missing.mcap": "no such file",
        "magic_only.mcap": "truncated",
        "garbage.mcap": "",
        ".": "is a directory",
    }
    for name, words in cases.items():
        r = _run_cli("info", str(tmp_path / name))
        assert r.returncode == (2 if name in ("missing.mcap", ".") else 1), name
        assert "Traceback" not in r.stderr, name
        assert r.stderr.count("\n") == 1 and r.stderr.startswith("strata log info: error:"), name
        assert words in r.stderr, (name, r.stderr)
    with pytest.raises(LogTruncatedError):
        describe(tmp_path / "cut.mcap")
    with pytest.raises(LogFileError):
        describe(tmp_path)
    with pytest.raises(LogFormatError):
        describe(tmp_path / "text.mcap")
    assert main(["info", str(log)]) == 0
