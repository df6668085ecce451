"""Rewrite a log whose writer died: ``strata log recover FILE -o OUT``.

A writer killed mid-run leaves no summary and maybe a torn last chunk, so a seeking
reader finds nothing. This reads the file in order, as far as its records are whole,
and writes every message of every complete chunk (and every unchunked message) to a
new, finished file, keeping the header profile, schemas, channels, metadata and
attachments. Chunks that fail their CRC or do not decompress are skipped and counted.
A metadata record ``strata.recovery`` in the output says what was salvaged and lost.

The output is written under a temporary name in its folder and renamed over ``OUT``
once finished and flushed, so a killed or failed recover leaves no partial file there
(only, if killed, a ``.OUT.*.recover.tmp`` beside it). An output that is the source
itself (same device and inode: the same path, a hard link, a bind mount) is refused.
"""

from __future__ import annotations

import logging
import os
import stat
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO

from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from controller.mcaplog._scan import open_log, scan
from controller.mcaplog.errors import (
    LogFileError,
    LogFormatError,
    LogTruncatedError,
)
from controller.mcaplog.writer import LogUsageError

logger = logging.getLogger(__name__)

RECOVERY_METADATA_NAME = "strata.recovery"

_COMPRESSIONS = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


@dataclass
class RecoveryReport:
    """What ``recover`` salvaged. Byte counts are of the source file."""

    source: str
    output: str
    source_finished: bool
    messages_recovered: int = 0
    chunks_recovered: int = 0
    chunks_lost: int = 0
    bytes_in_lost_chunks: int = 0
    messages_without_channel: int = 0
    schemas: int = 0
    channels: int = 0
    metadata: int = 0
    attachments: int = 0
    readable_bytes: int = 0
    bytes_lost_at_end: int = 0
    stop_reason: str = ""

    def summary(self) -> str:
        """One paragraph for the CLI."""
        lines = [
            f"recovered {self.messages_recovered} messages from "
            f"{self.chunks_recovered} complete chunks into {self.output} "
            f"({self.schemas} schemas, {self.channels} channels, {self.metadata} "
            f"metadata, {self.attachments} attachments)"
        ]
        if self.source_finished:
            lines.append("the source was a finished file: nothing was lost")
        elif self.bytes_lost_at_end:
            lines.append(
                f"lost: the last {self.bytes_lost_at_end} bytes ({self.stop_reason}); "
                "messages there were never complete on disk"
            )
        else:
            lines.append(
                "the source had no footer (its writer was killed) but ends on a "
                "whole record: no bytes lost on disk"
            )
        if self.chunks_lost:
            lines.append(
                f"lost: {self.chunks_lost} damaged chunk(s), {self.bytes_in_lost_chunks} bytes"
            )
        if self.messages_without_channel:
            lines.append(
                f"lost: {self.messages_without_channel} messages whose channel record "
                "was in a damaged chunk"
            )
        return "\n".join(lines)


def recover(
    source: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    chunk_size: int = 1024 * 1024,
    compression: str = "zstd",
) -> RecoveryReport:
    """Salvage ``source`` into the finished MCAP file ``output``.

    Raises:
        LogFileError: source missing / a directory, output not writable or the same file
            (device and inode) as the source.
        LogUsageError: an unknown ``compression``.
        LogFormatError: source is not an MCAP file, or holds not even a header.
    """
    src, out = Path(source), Path(output)
    if compression not in _COMPRESSIONS:
        raise LogUsageError(f"compression must be one of zstd, lz4, none; got {compression!r}")
    f, size = open_log(src)
    with f:
        if out.is_dir():
            raise LogFileError(f"{out}: is a directory; give an output file name")
        if _same_file(f, out):
            # device and inode, not paths: a hard link or a bind mount of the source has
            # another path but is the same file, and writing it would destroy the source
            raise LogFileError(
                f"{out}: is the file being recovered ({src}, a link to it or the same "
                "path); give another output file"
            )
        # A temporary name beside the output, renamed over it once finished: a recover
        # that is killed or fails leaves no partial file under the final name.
        try:
            fd, tmp_name = tempfile.mkstemp(
                prefix=f".{out.name}.", suffix=".recover.tmp", dir=out.parent
            )
        except OSError as e:
            raise LogFileError(f"{out}: cannot create: {e.strerror or e}") from None
        tmp = Path(tmp_name)
        report = RecoveryReport(source=str(src), output=str(out), source_finished=False)
        try:
            # the source's permissions, not mkstemp's 0600 nor wider than the source's
            os.fchmod(fd, stat.S_IMODE(os.fstat(f.fileno()).st_mode))
            with os.fdopen(fd, "wb") as out_file:
                writer = McapWriter(
                    out_file, chunk_size=chunk_size, compression=_COMPRESSIONS[compression]
                )
                _copy(f, size, src, writer, report)
                writer.add_metadata(
                    RECOVERY_METADATA_NAME, {k: str(v) for k, v in asdict(report).items()}
                )
                writer.finish()
                out_file.flush()
                os.fsync(out_file.fileno())
            os.replace(tmp, out)
        except OSError as e:
            tmp.unlink(missing_ok=True)
            raise LogFileError(f"{out}: cannot write: {e.strerror or e}") from None
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    logger.info("%s", report.summary())
    return report


def _same_file(src: IO[bytes], out: Path) -> bool:
    """Whether ``out`` exists and is the very file open as ``src`` (same device and inode)."""
    try:
        o = os.stat(out)
    except FileNotFoundError:
        return False
    except OSError as e:
        raise LogFileError(f"{out}: cannot check the output: {e.strerror or e}") from None
    s = os.fstat(src.fileno())
    return (o.st_dev, o.st_ino) == (s.st_dev, s.st_ino)


def _copy(f: object, size: int, src: Path, writer: McapWriter, report: RecoveryReport) -> None:
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    started = False

    def take(r: McapRecord) -> None:
        if isinstance(r, Schema):
            if r.id not in schema_ids:
                schema_ids[r.id] = writer.register_schema(r.name, r.encoding, r.data)
                report.schemas += 1
        elif isinstance(r, Channel):
            if r.id not in channel_ids:
                schema_id = schema_ids.get(r.schema_id, 0)
                if r.schema_id and not schema_id:
                    logger.warning(
                        "channel %s: its schema %d was lost; kept without schema",
                        r.topic,
                        r.schema_id,
                    )
                channel_ids[r.id] = writer.register_channel(
                    r.topic, r.message_encoding, schema_id, r.metadata
                )
                report.channels += 1
        elif isinstance(r, Message):
            cid = channel_ids.get(r.channel_id)
            if cid is None:
                report.messages_without_channel += 1
                return
            writer.add_message(cid, r.log_time, r.data, r.publish_time, r.sequence)
            report.messages_recovered += 1

    try:
        for item in scan(f, size, str(src), validate_crcs=True):  # type: ignore[arg-type]
            r = item.record
            report.readable_bytes = item.end
            if isinstance(r, Header):
                writer.start(profile=r.profile, library=f"strata log recover; was: {r.library}")
                started = True
                continue
            if not started:
                raise LogFormatError(f"{src}: the first record is not a header")
            if isinstance(r, Chunk):
                if item.error is not None:
                    report.chunks_lost += 1
                    report.bytes_in_lost_chunks += item.end - item.start
                    logger.warning("%s: chunk at byte %d lost: %s", src, item.start, item.error)
                    continue
                report.chunks_recovered += 1
                for inner in item.inner or []:
                    take(inner)
            elif isinstance(r, Metadata):
                writer.add_metadata(r.name, r.metadata)
                report.metadata += 1
            elif isinstance(r, Attachment):
                writer.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
                report.attachments += 1
            elif isinstance(r, DataEnd | Footer):
                # The summary repeats what the data section held: the data is all read.
                report.source_finished = True
                return
            else:
                take(r)
    except LogTruncatedError as e:
        if not started:
            raise LogFormatError(
                f"{src}: truncated before the end of its header; nothing to recover"
            ) from None
        report.readable_bytes = e.offset
        report.bytes_lost_at_end = size - e.offset
        report.stop_reason = "torn record, no footer" if report.bytes_lost_at_end else "no footer"
    except LogFormatError as e:
        if not started:
            raise
        # Framing is broken from here: nothing after it can be trusted.
        report.bytes_lost_at_end = size - report.readable_bytes
        report.stop_reason = f"corrupt record: {e}"
