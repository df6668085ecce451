"""What an MCAP file holds: ``strata log info FILE``.

Works on any MCAP file, not only Strata's: chunked or not, with or without a summary,
indexes, padding or CRCs, zstd / lz4 / uncompressed chunks (ROS 2 bags included).

When the summary section has complete statistics it is trusted (fast: nothing but the
end of the file is read). Otherwise, or with ``scan=True``, the whole file is read in
order (chunk CRCs checked). A file without a footer raises
:class:`~controller.mcaplog.errors.LogTruncatedError` whose ``partial`` attribute holds
what could be read.

Over 400 lines: the trusted-summary path and the full scan give one report and share
its types; both must agree record for record.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)

from controller.mcaplog._scan import (
    open_log,
    read_footer,
    read_record_at,
    read_summary_records,
    scan,
)
from controller.mcaplog.errors import LogFormatError, LogTruncatedError

# Log times above this (2000-01-01 in Unix ns) are shown as dates too.
_UNIX_2000_NS = 946_684_800 * 10**9


@dataclass
class ChannelInfo:
    """One channel: ``rate_hz`` is its message count over the log's duration (Hz, per
    second of the log's time base: robot seconds in a simulated run's log)."""

    id: int
    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    message_count: int
    rate_hz: float | None


@dataclass
class AttachmentInfo:
    name: str
    media_type: str
    size_bytes: int


@dataclass
class LogInfo:
    """Summary of one MCAP file. Times are the messages' log times, in nanoseconds.

    ``time_base`` is what they count, from a Strata log's metadata: ``"robot"`` (the
    simulator's clock), ``"wall"`` (Unix time), or None (not said: any other MCAP
    file, or a Strata log older than the time base); ``wall_duration_s`` is the wall
    time a robot-time log's recorder ran for, first to last message (None if unknown).
    """

    path: str
    size_bytes: int
    profile: str = ""
    library: str = ""
    finished: bool = False
    has_summary: bool = False
    has_statistics: bool = False
    source: str = "scan"
    message_count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    chunk_count: int = 0
    compressions: list[str] = field(default_factory=list)
    channels: list[ChannelInfo] = field(default_factory=list)
    metadata: list[str] = field(default_factory=list)
    attachments: list[AttachmentInfo] = field(default_factory=list)
    truncated_at: int | None = None
    notes: list[str] = field(default_factory=list)
    time_base: str | None = None
    wall_duration_s: float | None = None
    #: a robot-time log's control period (ns), None if not said
    period_ns: int | None = None

    @property
    def duration_s(self) -> float:
        """Log time from the first to the last message, in seconds (0 if < 2 messages);
        a robot-time log's last tick lasts one more period: 90 ticks of 1/30 s are 3 s."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        extra = (self.period_ns or 0) if self.time_base == "robot" else 0
        return (self.end_ns - self.start_ns + extra) / 1e9

    def channel_counts(self) -> dict[int, int]:
        """Messages per channel id."""
        return {c.id: c.message_count for c in self.channels}

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["duration_s"] = self.duration_s
        return d


def describe(path: str | os.PathLike[str], *, scan_all: bool = False) -> LogInfo:
    """Read what ``path`` holds (see the module docstring).

    Args:
        path: an MCAP file.
        scan_all: ignore the summary and read every record (checks chunk CRCs).

    Raises:
        LogFileError: missing file, directory, unreadable.
        LogFormatError: not MCAP, or corrupt.
        LogTruncatedError: no footer; ``e.partial`` is the LogInfo of what was read.
    """
    name = str(path)
    f, size = open_log(path)
    with f:
        info = LogInfo(path=name, size_bytes=size)
        footer = read_footer(f, size)
        if footer is not None and footer.summary_start != 0 and not scan_all:
            try:
                summary = read_summary_records(f, size, footer, name)
            except LogFormatError as e:
                # A damaged summary must not hide intact data: count from the records.
                info.notes.append(f"summary ignored: {e}")
                summary = []
            time_indexes = _from_summary(info, summary)
            if time_indexes is not None:
                info.finished = True
                info.has_summary = True
                info.source = "summary"
                _read_header(f, size, name, info)
                for mi in time_indexes:
                    try:
                        rec = read_record_at(f, size, mi.offset, mi.length, name)
                    except LogFormatError as e:
                        info.notes.append(f"metadata {mi.name!r} unreadable: {e}")
                        continue
                    if isinstance(rec, Metadata):
                        _take_time(info, rec)
                _finish(info)
                return info
        _from_scan(f, size, name, info, footer)
        _finish(info)
        return info


def _read_header(f: Any, size: int, name: str, info: LogInfo) -> None:
    for item in scan(f, size, name):
        if isinstance(item.record, Header):
            info.profile, info.library = item.record.profile, item.record.library
        return


def _from_summary(info: LogInfo, records: list[Any]) -> list[MetadataIndex] | None:
    """Fill ``info`` from summary records; None if they are too incomplete to trust, else
    the indexes of the metadata records that say the time base (read by the caller)."""
    stats: Statistics | None = None
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    chunk_indexes: list[ChunkIndex] = []
    metadata_indexes: list[MetadataIndex] = []
    attachment_indexes: list[AttachmentIndex] = []
    for r in records:
        if isinstance(r, Statistics):
            stats = r
        elif isinstance(r, Schema):
            schemas[r.id] = r
        elif isinstance(r, Channel):
            channels[r.id] = r
        elif isinstance(r, ChunkIndex):
            chunk_indexes.append(r)
        elif isinstance(r, MetadataIndex):
            metadata_indexes.append(r)
        elif isinstance(r, AttachmentIndex):
            attachment_indexes.append(r)
    info.has_statistics = stats is not None
    if stats is None:
        return None
    # Without the channel and schema records, or the indexes that name metadata and
    # attachments, the summary cannot say everything: read the file instead.
    if (
        len(channels) != stats.channel_count
        or any(cid not in channels for cid in stats.channel_message_counts)
        or any(c.schema_id != 0 and c.schema_id not in schemas for c in channels.values())
        or len(metadata_indexes) != stats.metadata_count
        or len(attachment_indexes) != stats.attachment_count
    ):
        return None
    info.message_count = stats.message_count
    if stats.message_count:
        info.start_ns, info.end_ns = stats.message_start_time, stats.message_end_time
    info.chunk_count = stats.chunk_count
    info.compressions = sorted({ci.compression or "none" for ci in chunk_indexes})
    for cid in sorted(channels):
        c = channels[cid]
        s = schemas.get(c.schema_id)
        info.channels.append(
            ChannelInfo(
                id=cid,
                topic=c.topic,
                schema_name=s.name if s else "",
                schema_encoding=s.encoding if s else "",
                message_encoding=c.message_encoding,
                message_count=stats.channel_message_counts.get(cid, 0),
                rate_hz=None,
            )
        )
    info.metadata = [m.name for m in sorted(metadata_indexes, key=lambda m: m.offset)]
    info.attachments = [
        AttachmentInfo(a.name, a.media_type, a.data_size)
        for a in sorted(attachment_indexes, key=lambda a: a.offset)
    ]
    return sorted((m for m in metadata_indexes if m.name in _TIME_RECORDS), key=lambda m: m.offset)


def _from_scan(f: Any, size: int, name: str, info: LogInfo, footer: Footer | None) -> None:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    compressions: set[str] = set()
    in_data = True

    def take(r: Any) -> None:
        if isinstance(r, Message):
            if not in_data:
                return
            counts[r.channel_id] = counts.get(r.channel_id, 0) + 1
            info.message_count += 1
            info.start_ns = r.log_time if info.start_ns is None else min(info.start_ns, r.log_time)
            info.end_ns = r.log_time if info.end_ns is None else max(info.end_ns, r.log_time)
        elif isinstance(r, Schema):
            schemas.setdefault(r.id, r)
        elif isinstance(r, Channel):
            channels.setdefault(r.id, r)

    try:
        for item in scan(f, size, name, validate_crcs=True):
            r = item.record
            if isinstance(r, Header):
                info.profile, info.library = r.profile, r.library
            elif isinstance(r, Chunk):
                if item.error is not None:
                    raise LogFormatError(
                        f"{name}: the chunk at byte {item.start} does not decode: {item.error}"
                    )
                info.chunk_count += 1
                compressions.add(r.compression or "none")
                for inner in item.inner or []:
                    take(inner)
            elif isinstance(r, Metadata):
                info.metadata.append(r.name)
                _take_time(info, r)
            elif isinstance(r, Attachment):
                info.attachments.append(AttachmentInfo(r.name, r.media_type, len(r.data)))
            elif isinstance(r, DataEnd):
                in_data = False
            elif isinstance(r, Statistics):
                info.has_statistics = True
            elif isinstance(r, Footer):
                info.finished = True
                info.has_summary = r.summary_start != 0
            else:
                take(r)
    except LogFormatError as e:
        if in_data or footer is None:
            if not isinstance(e, LogTruncatedError):
                raise
            _partial(info, e, schemas, channels, counts, compressions)
            raise
        # The data section ended well (DataEnd) and the file has a footer: only the
        # summary is damaged, the counts stand.
        info.notes.append(f"summary section unreadable: {e}")
        info.finished = True
        info.has_summary = footer.summary_start != 0
    _fill_channels(info, schemas, channels, counts, compressions)


def _partial(
    info: LogInfo,
    e: LogTruncatedError,
    schemas: dict[int, Schema],
    channels: dict[int, Channel],
    counts: dict[int, int],
    compressions: set[str],
) -> None:
    info.truncated_at = e.offset
    _fill_channels(info, schemas, channels, counts, compressions)
    _finish(info)
    e.partial = info  # type: ignore[attr-defined]


def _fill_channels(
    info: LogInfo,
    schemas: dict[int, Schema],
    channels: dict[int, Channel],
    counts: dict[int, int],
    compressions: set[str],
) -> None:
    info.compressions = sorted(compressions)
    info.channels = []
    for cid in sorted(set(channels) | set(counts)):
        c = channels.get(cid)
        s = schemas.get(c.schema_id) if c else None
        info.channels.append(
            ChannelInfo(
                id=cid,
                topic=c.topic if c else "?",
                schema_name=s.name if s else "",
                schema_encoding=s.encoding if s else "",
                message_encoding=c.message_encoding if c else "",
                message_count=counts.get(cid, 0),
                rate_hz=None,
            )
        )


#: Strata's metadata records that say what the log's times count
_TIME_RECORDS = ("strata.run", "strata.time")


def _take_time(info: LogInfo, r: Metadata) -> None:
    if r.name not in _TIME_RECORDS:
        return
    base = r.metadata.get("time_base")
    if base in ("robot", "wall"):
        info.time_base = base
    period = r.metadata.get("period_ns", "")
    if period.isdigit():
        info.period_ns = int(period)
    wall = r.metadata.get("wall_duration_s")
    if wall:
        try:
            info.wall_duration_s = float(wall)
        except ValueError:
            info.notes.append(f"metadata {r.name!r}: wall_duration_s {wall!r} is not a number")


def _finish(info: LogInfo) -> None:
    d = info.duration_s
    for c in info.channels:
        c.rate_hz = c.message_count / d if d > 0 else None


def _fmt_time(ns: int) -> str:
    if ns >= _UNIX_2000_NS:
        when = _dt.datetime.fromtimestamp(ns / 1e9, tz=_dt.UTC)
        return f"{ns} ns ({when.isoformat(timespec='milliseconds').replace('+00:00', 'Z')})"
    return f"{ns} ns"


def _fmt_durations(info: LogInfo) -> str:
    if info.time_base == "robot":
        wall = (
            f"{info.wall_duration_s:.3f} s wall"
            if info.wall_duration_s is not None
            else "wall time unknown (the recorder did not finish the file)"
        )
        return (
            f"robot time (simulated): {info.duration_s:.3f} s robot, {wall}; rates per robot second"
        )
    if info.time_base == "wall":
        return f"wall time: {info.duration_s:.3f} s wall (= robot time on hardware)"
    return "log time (time base not recorded)"


def _fmt_size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n} B" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000  # type: ignore[assignment]
    return f"{n} B"  # pragma: no cover


def format_info(info: LogInfo) -> str:
    """The human-readable report ``strata log info`` prints."""
    yes = {True: "yes", False: "no"}
    lines = [
        f"file:        {info.path} ({_fmt_size(info.size_bytes)})",
        f"header:      profile {info.profile!r}, library {info.library!r}",
    ]
    if info.finished:
        lines.append(
            f"finished:    yes; summary: {yes[info.has_summary]} (statistics: "
            f"{yes[info.has_statistics]}); counted from: {info.source}"
        )
    else:
        lines.append(
            f"finished:    NO: no footer, readable up to byte {info.truncated_at}"
            " (run `strata log recover`)"
        )
    if info.message_count and info.start_ns is not None and info.end_ns is not None:
        lines.append(f"messages:    {info.message_count} over {info.duration_s:.3f} s")
        lines.append(f"time:        {_fmt_durations(info)}")
        lines.append(f"start:       {_fmt_time(info.start_ns)}")
        lines.append(f"end:         {_fmt_time(info.end_ns)}")
    else:
        lines.append("messages:    0")
    comp = f" ({', '.join(info.compressions)})" if info.compressions else ""
    lines.append(f"chunks:      {info.chunk_count}{comp}")
    lines.append(f"channels:    {len(info.channels)}")
    if info.channels:
        rows = [("id", "topic", "messages", "rate Hz", "schema", "schema enc.", "msg enc.")]
        for c in info.channels:
            rate = f"{c.rate_hz:.2f}" if c.rate_hz is not None else "-"
            rows.append(
                (
                    str(c.id),
                    c.topic,
                    str(c.message_count),
                    rate,
                    c.schema_name or "-",
                    c.schema_encoding or "-",
                    c.message_encoding or "-",
                )
            )
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        for r in rows:
            lines.append(
                "  " + "  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip()
            )
    lines.append(
        f"metadata:    {len(info.metadata)}"
        + (f": {', '.join(info.metadata)}" if info.metadata else "")
    )
    lines.append(f"attachments: {len(info.attachments)}")
    for a in info.attachments:
        lines.append(f"  {a.name} ({a.media_type or '-'}, {a.size_bytes} B)")
    for note in info.notes:
        lines.append(f"note:        {note}")
    return "\n".join(lines)


def format_json(info: LogInfo) -> str:
    return json.dumps(info.to_dict(), indent=2, sort_keys=True)


def main_info(
    path: str | Path, *, as_json: bool = False, scan_all: bool = False
) -> tuple[int, str, str]:
    """Run ``strata log info``: returns (exit code, stdout text, stderr text)."""
    from controller.mcaplog.errors import LogError, LogFileError

    try:
        info = describe(path, scan_all=scan_all)
    except LogTruncatedError as e:
        partial = getattr(e, "partial", None)
        out = "" if partial is None else (format_json(partial) if as_json else format_info(partial))
        return 1, out, f"error: {e}"
    except LogError as e:  # 2: the file is not there or not readable; 1: it is damaged
        return 2 if isinstance(e, LogFileError) else 1, "", f"error: {e}"
    return 0, format_json(info) if as_json else format_info(info), ""
