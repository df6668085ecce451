"""Reading an MCAP file record by record, in file order, knowing where each one ends.

Shared by ``info`` (when a file has no usable summary), ``recover`` and the reader:
every failure comes out as one of :mod:`controller.mcaplog.errors`, never as the
``mcap`` library's or ``struct``'s exception from deep inside.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Chunk, Footer, McapRecord
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk

from controller.mcaplog.errors import LogFileError, LogFormatError, LogTruncatedError

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Footer record (opcode, length, summary_start, summary_offset_start, crc) + magic.
FOOTER_AND_MAGIC_SIZE = 1 + 8 + 8 + 8 + 4 + MAGIC_SIZE

# What a damaged record can raise from inside the mcap library and its decompressors.
DECODE_ERRORS: tuple[type[BaseException], ...] = (
    McapError,
    ValueError,
    struct.error,
    UnicodeDecodeError,
    EOFError,
    RuntimeError,
    MemoryError,
    OverflowError,
    KeyError,
    IndexError,
)
try:
    import zstandard

    DECODE_ERRORS += (zstandard.ZstdError,)
except ImportError:  # pragma: no cover - zstandard is a dependency
    pass


def open_log(path: str | os.PathLike[str]) -> tuple[IO[bytes], int]:
    """Open an MCAP file for reading; return (file, size in bytes) with its magic checked.

    Raises:
        LogFileError: missing, a directory, unreadable.
        LogFormatError: not an MCAP file.
        LogTruncatedError: shorter than its opening magic.
    """
    p = Path(path)
    if not p.exists():
        raise LogFileError(f"{p}: no such file")
    if p.is_dir():
        raise LogFileError(f"{p}: is a directory, not an MCAP file")
    try:
        f = open(p, "rb")  # noqa: SIM115 - returned to the caller
    except OSError as e:
        raise LogFileError(f"{p}: cannot open: {e.strerror or e}") from None
    size = os.fstat(f.fileno()).st_size
    magic = f.read(MAGIC_SIZE)
    if magic != MCAP_MAGIC:
        f.close()
        if len(magic) < MAGIC_SIZE and MCAP_MAGIC.startswith(magic):
            raise LogTruncatedError(f"{p}: truncated MCAP file ({size} bytes, no records)", 0)
        raise LogFormatError(f"{p}: not an MCAP file (it does not start with the MCAP magic)")
    f.seek(0)
    return f, size


@dataclass
class ScanItem:
    """One top-level record; for a chunk, ``inner`` holds its records (or ``error``)."""

    record: McapRecord
    start: int
    end: int
    inner: list[McapRecord] | None = None
    error: str | None = None


def scan(f: IO[bytes], size: int, name: str, *, validate_crcs: bool = True) -> Iterator[ScanItem]:
    """Yield every top-level record of ``f`` in file order, chunks opened.

    A chunk that does not decode (bad CRC, bad compression) comes with ``error`` set
    and no ``inner`` records; the scan goes on, since the record framing is intact.

    Raises:
        LogTruncatedError: the file ends before the footer and its closing magic
            (``offset``: end of the last complete record).
        LogFormatError: a record that cannot be parsed.
    """
    f.seek(0)
    reader = StreamReader(f, emit_chunks=True, validate_crcs=False, record_size_limit=size)
    records = reader.records
    start = 0
    last_end = MAGIC_SIZE
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except (EndOfFile, struct.error, EOFError) as e:
            at = last_end
            where = f"after byte {at} of {size}" if at < size else f"at its end ({size} bytes)"
            raise LogTruncatedError(
                f"{name}: truncated MCAP file: it stops {where} without a footer "
                f"(writer killed or still running, or an incomplete copy)",
                at,
            ) from e
        except DECODE_ERRORS as e:
            if _record_overruns(f, last_end, size):
                raise LogTruncatedError(
                    f"{name}: truncated (or corrupt) MCAP file: the record at byte {last_end} "
                    f"runs past the end of the file (byte {size}); there is no footer",
                    last_end,
                ) from None
            raise LogFormatError(
                f"{name}: corrupt MCAP record after byte {last_end}: {_short(e)}"
            ) from None
        end = f.tell()
        start, last_end = last_end, end
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=validate_crcs)
            except DECODE_ERRORS as e:
                yield ScanItem(record, start, end, None, _short(e))
                continue
            yield ScanItem(record, start, end, inner)
        else:
            yield ScanItem(record, start, end)
        if isinstance(record, Footer):
            # The reader checks the closing magic after the footer.
            try:
                next(records)
            except StopIteration:
                return
            except DECODE_ERRORS + (EndOfFile,) as e:
                raise LogFormatError(
                    f"{name}: bad closing magic after the footer: {_short(e)}"
                ) from None
            return


def read_footer(f: IO[bytes], size: int) -> Footer | None:
    """The footer at the end of ``f``, or None if the file does not end with one."""
    if size < MAGIC_SIZE + FOOTER_AND_MAGIC_SIZE:
        return None
    f.seek(size - FOOTER_AND_MAGIC_SIZE)
    tail = f.read(FOOTER_AND_MAGIC_SIZE)
    if tail[-MAGIC_SIZE:] != MCAP_MAGIC or tail[0] != 0x02:
        return None
    (length,) = struct.unpack_from("<Q", tail, 1)
    if length != 20:
        return None
    summary_start, summary_offset_start, crc = struct.unpack_from("<QQI", tail, 9)
    if summary_start > size or summary_offset_start > size:
        return None
    return Footer(
        summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc
    )


def read_summary_records(f: IO[bytes], size: int, footer: Footer, name: str) -> list[McapRecord]:
    """The records of the summary section (checked against the footer's CRC if set)."""
    f.seek(footer.summary_start)
    # Summary section + footer record up to (not including) its CRC field.
    data = f.read(size - MAGIC_SIZE - 4 - footer.summary_start)
    if footer.summary_crc != 0 and zlib.crc32(data) != footer.summary_crc:
        raise LogFormatError(f"{name}: summary section fails its CRC check")
    body = data[: len(data) - (1 + 8 + 8 + 8)]
    reader = StreamReader(io.BytesIO(body), skip_magic=True, record_size_limit=len(body))
    out: list[McapRecord] = []
    it = reader.records
    try:
        for record in it:
            out.append(record)
    except EndOfFile:
        pass  # the body ends where the footer began
    except DECODE_ERRORS as e:
        raise LogFormatError(f"{name}: corrupt summary section: {_short(e)}") from None
    return out


def read_record_at(f: IO[bytes], size: int, offset: int, length: int, name: str) -> McapRecord:
    """The one record at byte ``offset`` whose whole length (opcode and length field
    included) is ``length``, e.g. from a metadata index."""
    if offset < 0 or length < 9 or offset + length > size:
        raise LogFormatError(f"{name}: a record index points outside the file ({offset}+{length})")
    f.seek(offset)
    reader = StreamReader(io.BytesIO(f.read(length)), skip_magic=True, record_size_limit=length)
    try:
        return next(iter(reader.records))
    except (EndOfFile, StopIteration, *DECODE_ERRORS) as e:
        raise LogFormatError(
            f"{name}: the record at byte {offset} does not decode: {_short(e)}"
        ) from None


def _record_overruns(f: IO[bytes], start: int, size: int) -> bool:
    """Whether the record at ``start`` claims to end past the end of the file."""
    f.seek(start)
    head = f.read(9)
    if len(head) < 9:
        return True
    (length,) = struct.unpack_from("<Q", head, 1)
    return start + 9 + length > size


def _short(e: BaseException) -> str:
    text = str(e).strip() or type(e).__name__
    return text.splitlines()[0][:200]
