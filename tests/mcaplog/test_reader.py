"""A foxglove.RawImage channel written through LogWriter decodes with mcap's protobuf decoder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set

from controller.mcaplog.errors import LogFormatError, LogTruncatedError
from controller.mcaplog.reader import iter_decoded, iter_raw, read_metadata
from controller.mcaplog.writer import LogWriter


def _image(i: int, rng: np.random.Generator) -> RawImage:
    pixels = rng.integers(0, 256, size=(24, 32, 3), dtype=np.uint8)
    t = 1_700_000_000_000_000_000 + i * 6_666_667
    return RawImage(
        timestamp=Timestamp(seconds=t // 10**9, nanos=t % 10**9),
        frame_id="front",
        width=32,
        height=24,
        encoding="rgb8",
        step=96,
        data=pixels.tobytes(),
    )


def test_rawimage_roundtrip_through_the_mcap_protobuf_decoder(tmp_path: Path) -> None:
    log = tmp_path / "img.mcap"
    fds = build_file_descriptor_set(RawImage).SerializeToString()
    rng = np.random.default_rng(5)
    images = [_image(i, rng) for i in range(20)]
    with LogWriter(log, chunk_size=10_000) as w:
        ch = w.add_channel(
            "strata/camera/front/image", RawImage.DESCRIPTOR.full_name, "protobuf", fds, "protobuf"
        )
        other = w.add_channel("strata/raw", "", "", b"", "application/octet-stream")
        for i, img in enumerate(images):
            t = img.timestamp.seconds * 10**9 + img.timestamp.nanos
            w.write(ch, img.SerializeToString(), t, t, i)
            w.write(other, b"raw%d" % i, t, t, i)

    # The mcap library itself, as Foxglove-side tools read it.
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [
            (s.name, s.encoding, m.log_time, d)
            for s, _, m, d in reader.iter_decoded_messages(topics=["strata/camera/front/image"])
        ]
    assert len(decoded) == 20
    for (name, enc, t, d), img in zip(decoded, images, strict=True):
        assert (name, enc) == ("foxglove.RawImage", "protobuf")
        assert d.width == 32 and d.height == 24 and d.encoding == "rgb8" and d.step == 96
        assert d.data == img.data and d.timestamp.nanos == img.timestamp.nanos
        assert t == img.timestamp.seconds * 10**9 + img.timestamp.nanos

    # Our helpers: decoded in log order, and the raw bytes for replay.
    ours = list(iter_decoded(log, "strata/camera/front/image"))
    assert [m.message.data for m in ours] == [img.data for img in images]
    frame = np.frombuffer(ours[3].message.data, np.uint8).reshape(24, 32, 3)
    assert frame.shape == (24, 32, 3)
    raw = list(iter_raw(log))
    assert len(raw) == 40
    assert [m.data for m in raw if m.topic == "strata/raw"] == [b"raw%d" % i for i in range(20)]
    assert all(a.log_time_ns <= b.log_time_ns for a, b in zip(raw, raw[1:], strict=False))
    assert "strata.run" in read_metadata(log)
    # A channel without a protobuf schema cannot be decoded: a clear error.
    with pytest.raises(LogFormatError):
        list(iter_decoded(log, "strata/raw"))


def test_unfinished_log_asks_for_recover(tmp_path: Path) -> None:
    log = tmp_path / "a.mcap"
    with LogWriter(log) as w:
        ch = w.add_channel("t", "", "", b"", "raw")
        w.write(ch, b"x", 1, 1)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[:-40])
    with pytest.raises(LogTruncatedError, match="recover"):
        list(iter_raw(cut))
