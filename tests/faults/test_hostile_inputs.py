"""Each bad input of issue 14 on a real file: one line and a non-zero exit from the
CLI, the project's own error from the library, and nothing destroyed."""

from __future__ import annotations

import io
import json
import os
import re
import signal
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from controller import messages
from controller.config import load_config
from controller.learning.errors import HierarchyFileError
from controller.learning.store import load
from controller.mcaplog.errors import LogFileError, LogFormatError
from controller.mcaplog.reader import iter_raw
from controller.mcaplog.recover import recover
from controller.mcaplog.writer import LogWriter
from tests.faults.fuzz_files import mcap_length_fields, write_seed_hierarchy

ROOT = Path(__file__).resolve().parents[2]
T0 = 1_800_000_000_000_000_000


def _log(path: Path, ticks: int = 60, gap_ns: int = 0, goal_schema: bytes | None = None) -> Path:
    cfg = load_config(seed=3)
    robot = cfg.robot.id
    with LogWriter(path, config=cfg, seed=3, queue_size=0, chunk_size=600) as w:
        ch = {}
        for topic in ("vision/goal", "wheels/command"):
            s = messages.schema_of(messages.TOPICS[topic])
            data = goal_schema if goal_schema is not None and topic == "vision/goal" else s.data
            ch[topic] = w.add_channel(
                messages.key(robot, topic), s.name, s.encoding, data, s.message_encoding
            )
        for t in range(ticks):
            st = T0 + t * 20_000_000 + (gap_ns if t >= ticks // 2 else 0)
            g = messages.VisionGoal(tick=t, stamp_ns=st)
            g.goal_wide.visible, g.goal_wide.u, g.goal_wide.v, g.goal_wide.area_px = 1, 0.5, 0.5, 9
            w.write(ch["vision/goal"], messages.encode(g), st, st, t)
            c = messages.WheelCommand(tick=t, stamp_ns=st, left=0.2, right=-0.1, source="explorer")
            w.write(ch["wheels/command"], messages.encode(c), st + 1000, st, t)
    return path


def _chunks(data: bytes) -> list[int]:
    return [at - 1 for at in mcap_length_fields(data) if data[at - 1] == 0x06]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from controller.cli import main; sys.exit(main())",
            *args,
        ],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=120,
    )


def _one_line_error(r: subprocess.CompletedProcess[str], *words: str) -> None:
    assert r.returncode != 0, r.stdout
    assert "Traceback" not in r.stderr, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1, r.stderr
    for w in words:
        assert w in errors[0], errors[0]


# -- recover ------------------------------------------------------------------------------
def test_recover_refuses_a_hard_link_of_its_source(tmp_path: Path) -> None:
    src = _log(tmp_path / "src.mcap")
    before = src.read_bytes()
    os.link(src, tmp_path / "link.mcap")
    for out in (tmp_path / "link.mcap", tmp_path / "." / "src.mcap"):
        with pytest.raises(LogFileError, match="is the file being recovered"):
            recover(src, out)
    assert src.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.mcap", "src.mcap"]


def test_a_killed_recover_leaves_nothing_under_the_final_name(tmp_path: Path) -> None:
    src = tmp_path / "big.mcap"
    rng = np.random.default_rng(0)
    with LogWriter(src, queue_size=0, compression="none") as w:
        c = w.add_channel("strata/r0/blob", "b", "", b"", "raw")
        for i in range(400):  # 40 MB that do not compress: recover takes seconds
            w.write(c, rng.bytes(100_000), T0 + i, T0 + i, i)
    out = tmp_path / "out.mcap"
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from controller.mcaplog.recover import recover; "
            "recover(sys.argv[1], sys.argv[2])",
            str(src),
            str(out),
        ],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        deadline = time.monotonic() + 60
        # killed once the temporary holds a few MB of the ~40: mid-copy
        while sum(t.stat().st_size for t in tmp_path.glob(".out.mcap.*.recover.tmp")) < 4e6:
            assert child.poll() is None and time.monotonic() < deadline, "recover ended first"
            time.sleep(0.002)
        child.send_signal(signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL
    assert not out.exists()
    # a recover that finishes leaves the file, and no temporary
    for tmp in tmp_path.glob(".out.mcap.*.recover.tmp"):
        tmp.unlink()
    recover(src, out)
    assert sum(1 for _ in iter_raw(out)) == 400
    assert not list(tmp_path.glob("*.tmp"))


# -- damaged logs through the CLIs ----------------------------------------------------------
@pytest.fixture
def damaged(tmp_path: Path) -> dict[str, Path]:
    good = _log(tmp_path / "good.mcap")
    data = good.read_bytes()
    second = _chunks(data)[1]
    out = {"good": good}
    zstd = bytearray(data)
    # the chunk's compressed bytes start with the zstd frame's magic
    zstd_at = data.index(b"\x28\xb5\x2f\xfd", second)
    for i in range(zstd_at, zstd_at + 4):
        zstd[i] ^= 0xFF
    out["zstd"] = tmp_path / "zstd.mcap"
    out["zstd"].write_bytes(zstd)
    crc = bytearray(data)
    crc[second + 9 + 24] ^= 0xFF  # the chunk's uncompressed CRC
    out["crc"] = tmp_path / "crc.mcap"
    out["crc"].write_bytes(crc)
    out["schema"] = _log(tmp_path / "schema.mcap", goal_schema=b"\xff\x13garbage")
    return out


def test_a_corrupt_zstd_chunk_is_one_line_everywhere(
    damaged: dict[str, Path], tmp_path: Path
) -> None:
    z = str(damaged["zstd"])
    _one_line_error(_cli("log", "plot", z, "-o", str(tmp_path / "p")), "ZstdError")
    _one_line_error(_cli("train", "--log", z, "-o", str(tmp_path / "h.npz")), "ZstdError")
    _one_line_error(
        _cli(
            "log",
            "replay",
            z,
            "--fast",
            "--listen",
            "tcp/127.0.0.1:0",
            "--wait",
            "0",
            "--linger",
            "0",
            "-q",
        ),
        "ZstdError",
    )


def test_a_chunk_failing_its_crc_is_refused_and_recover_drops_it(
    damaged: dict[str, Path], tmp_path: Path
) -> None:
    with pytest.raises(LogFormatError, match="fails its CRC check.*strata log recover"):
        list(iter_raw(damaged["crc"]))
    _one_line_error(
        _cli("train", "--log", str(damaged["crc"]), "-o", str(tmp_path / "h.npz")), "CRC"
    )
    rep = recover(damaged["crc"], tmp_path / "fixed.mcap")
    assert rep.chunks_lost == 1
    n_good = sum(1 for _ in iter_raw(damaged["good"]))
    assert 0 < sum(1 for _ in iter_raw(tmp_path / "fixed.mcap")) < n_good


def test_a_garbage_schema_is_one_line(damaged: dict[str, Path], tmp_path: Path) -> None:
    r = _cli("train", "--log", str(damaged["schema"]), "-o", str(tmp_path / "h.npz"))
    _one_line_error(r, "DecodeError")


def test_replay_cuts_an_absurd_gap(tmp_path: Path) -> None:
    from controller.bus import BusOptions
    from controller.mcaplog.replay import replay

    log = _log(tmp_path / "gap.mcap", ticks=6, gap_ns=2**62)
    t0 = time.monotonic()
    rep = replay(log, BusOptions(listen=["tcp/127.0.0.1:0"]), wait_s=0, linger_s=0, max_gap_s=0.5)
    assert time.monotonic() - t0 < 20
    assert rep.messages == 12 and rep.gaps_capped == 1
    assert rep.gap_skipped_s > 4e9
    assert "cut short" in rep.summary()


# -- hierarchy files ----------------------------------------------------------------------
def _rewrite(src: Path, dst: Path, change) -> Path:
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(str(arrays["header"]))
    change(header, arrays)
    arrays["header"] = np.array(json.dumps(header))
    np.savez(dst, **arrays)
    return dst


def _nan(h, a):
    a["L0_Q"] = a["L0_Q"].copy()
    a["L0_Q"].flat[5] = np.nan


def _inf(h, a):
    a["L1_Q"] = a["L1_Q"].copy()
    a["L1_Q"].flat[0] = -np.inf


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (lambda h, a: h["layers"][0].update(n_states="18"), "'layers[0].n_states'"),
        (lambda h, a: h.update(layers={"a": 1}), "'layers'"),
        (lambda h, a: h.pop("n_bottom_actions"), "'n_bottom_actions'"),
        (lambda h, a: h.update(config=[]), "'config'"),
        (lambda h, a: a.update(L0_Q=a["L0_Q"].astype(str)), "L0_Q has dtype <U"),
        (_nan, "L0_Q holds 1 non-finite"),
        (_inf, "L1_Q holds 1 non-finite"),
        (lambda h, a: a.update(L0_tr_a_idx=a["L0_tr_a_idx"] + 100), "L0_tr_a_idx"),
    ],
)
def test_a_bad_hierarchy_is_refused_naming_the_field(tmp_path: Path, change, words: str) -> None:
    bad = _rewrite(write_seed_hierarchy(tmp_path), tmp_path / "bad.npz", change)
    with pytest.raises(HierarchyFileError, match=re.escape(words)):
        load(bad)


def test_an_npy_header_declaring_2_40_elements_allocates_nothing(tmp_path: Path) -> None:
    seed = write_seed_hierarchy(tmp_path)
    buf = io.BytesIO()
    with zipfile.ZipFile(seed) as zin, zipfile.ZipFile(buf, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "L0_Q.npy":
                (hlen,) = struct.unpack_from("<H", data, 8)
                text = data[10 : 10 + hlen].decode("latin1")
                new = re.sub(r"'shape': \([^)]*\)", "'shape': (1024, 1024, 1048576)", text)
                new = new.rstrip().ljust(hlen - 1) + "\n"
                data = data[:10] + new.encode("latin1") + data[10 + hlen :]
            zout.writestr(info.filename, data)
    (bad := tmp_path / "big.npz").write_bytes(buf.getvalue())
    with pytest.raises(HierarchyFileError, match=r"declares shape \(1024, 1024, 1048576\)"):
        load(bad)


def test_train_output_errors_are_one_line(damaged: dict[str, Path], tmp_path: Path) -> None:
    log = str(damaged["good"])
    _one_line_error(
        _cli("train", "--log", log, "-o", str(tmp_path / "no" / "h.npz")), "No such file"
    )
    (tmp_path / "folder").mkdir()
    _one_line_error(_cli("train", "--log", log, "-o", str(tmp_path / "folder")), "is a directory")
    # a device is never renamed over (root would have replaced /dev/full with a file)
    _one_line_error(_cli("train", "--log", log, "-o", "/dev/full"), "not a regular file")
    assert Path("/dev/full").is_char_device()


def test_train_onto_a_full_disk_is_one_line(damaged: dict[str, Path], tmp_path: Path) -> None:
    tiny = tmp_path / "tiny"
    tiny.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(tiny)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tiny tmpfs here: {r.stderr.decode().strip()}")
    try:
        r2 = _cli("train", "--log", str(damaged["good"]), "-o", str(tiny / "h.npz"))
        _one_line_error(r2, "No space left")
        assert not list(tiny.iterdir())  # the temporary was removed
    finally:
        subprocess.run(["umount", str(tiny)], check=False)
