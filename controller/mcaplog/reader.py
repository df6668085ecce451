"""Reading a finished log's messages, for the plot and replay tools.

- :func:`iter_raw`: the recorded bytes of chosen topics in log-time order (replay
  republishes exactly these).
- :func:`iter_decoded`: the same, decoded to protobuf objects with
  ``mcap_protobuf.decoder.DecoderFactory`` (the classes are built from the schema held in
  the log, so no generated code is needed; ``foxglove.RawImage`` comes back as one).
- :func:`channel_counts`: the topics of a log and their message counts.
- :func:`read_metadata` / :func:`run_metadata`: the metadata records, and the run's
  config, seed and software version that :class:`~controller.mcaplog.writer.LogWriter`
  stores; :func:`time_base`: what the log's times count ("robot" or "wall").
- :func:`wall_times`: a robot-time log's wall times, per channel and sequence.

An unfinished log (writer killed) raises LogTruncatedError: run ``strata log recover``.
A damaged one (a chunk failing its CRC or not decompressing, a garbage schema or
message) raises LogFormatError: the readers refuse it rather than skip data silently;
``strata log recover`` copies what is intact and says what it dropped.
"""

from __future__ import annotations

import errno
import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import IO, Any

from google.protobuf.message import Error as ProtobufError
from mcap.reader import McapReader, make_reader
from mcap.stream_reader import CRCValidationError
from mcap_protobuf.decoder import DecoderFactory

from controller.mcaplog._scan import DECODE_ERRORS, open_log, read_footer
from controller.mcaplog.errors import LogError, LogFileError, LogFormatError, LogTruncatedError
from controller.mcaplog.writer import RUN_METADATA_NAME, TIME_METADATA_NAME

#: the attachment in which a simulated run's recorder keeps the wall times
WALL_TIMES_NAME = "strata.wall_times"

# What a damaged file can raise from the mcap library, its decompressors (ZstdError,
# lz4's RuntimeError) and the protobuf decoder (a garbage schema or message: DecodeError).
_READ_ERRORS = DECODE_ERRORS + (ProtobufError, TypeError, OSError)
_RECOVER_HINT = (
    "run `strata log recover` to copy what is intact (damaged chunks are dropped and counted)"
)


def _read_error(path: str | os.PathLike[str], what: str, e: BaseException) -> LogError:
    """One line for a damaged file; a chunk failing its CRC points to ``log recover``."""
    text = (str(e).strip() or type(e).__name__).splitlines()[0][:200]
    if isinstance(e, OSError):
        if e.errno == errno.EINVAL:  # a seek to a negative offset from a corrupt index
            return LogFormatError(f"{path}: {what}: the summary points outside the file")
        return LogFileError(f"{path}: {what}: {e.strerror or text}")
    if isinstance(e, CRCValidationError):
        return LogFormatError(
            f"{path}: {what}: a chunk fails its CRC check ({text}); {_RECOVER_HINT}"
        )
    return LogFormatError(f"{path}: {what}: {type(e).__name__}: {text}")


@dataclass(frozen=True)
class RawMessage:
    """One recorded message; times are integer nanoseconds as recorded."""

    topic: str
    channel_id: int
    schema_name: str
    schema_encoding: str
    message_encoding: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


@dataclass(frozen=True)
class DecodedMessage:
    """One recorded message decoded; ``message`` is a protobuf message object."""

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    message: Any


def _open_finished(path: str | os.PathLike[str]) -> tuple[IO[bytes], McapReader]:
    f, size = open_log(path)
    if read_footer(f, size) is None:
        f.close()
        raise LogTruncatedError(
            f"{path}: unfinished log (no footer); run "
            f"`strata log recover {path} -o FIXED.mcap` first",
            0,
        )
    f.seek(0)
    # CRCs checked: a chunk whose bytes changed on disk is refused, not read as garbage
    # (docs/logs.md: the readers refuse, `strata log recover` drops and counts)
    return f, make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])


def _topics(topics: Iterable[str] | str | None) -> list[str] | None:
    if topics is None:
        return None
    return [topics] if isinstance(topics, str) else list(topics)


def iter_raw(
    path: str | os.PathLike[str],
    topics: Iterable[str] | str | None = None,
) -> Iterator[RawMessage]:
    """Messages of ``topics`` (all if None) in log-time order, as the bytes recorded.

    Raises:
        LogFileError, LogFormatError, LogTruncatedError: see :mod:`controller.mcaplog.errors`.
    """
    f, reader = _open_finished(path)
    with f:
        try:
            for schema, channel, msg in reader.iter_messages(
                topics=_topics(topics), log_time_order=True
            ):
                yield RawMessage(
                    topic=channel.topic,
                    channel_id=channel.id,
                    schema_name=schema.name if schema else "",
                    schema_encoding=schema.encoding if schema else "",
                    message_encoding=channel.message_encoding,
                    log_time_ns=msg.log_time,
                    publish_time_ns=msg.publish_time,
                    sequence=msg.sequence,
                    data=msg.data,
                )
        except _READ_ERRORS as e:
            raise _read_error(path, "cannot read messages", e) from None


def iter_decoded(
    path: str | os.PathLike[str],
    topics: Iterable[str] | str | None = None,
) -> Iterator[DecodedMessage]:
    """Messages of ``topics`` in log-time order, decoded from their protobuf schema.

    Raises:
        LogFormatError: a channel is not protobuf, or a message does not decode.
    """
    f, reader = _open_finished(path)
    with f:
        try:
            for schema, channel, msg, decoded in reader.iter_decoded_messages(
                topics=_topics(topics), log_time_order=True
            ):
                yield DecodedMessage(
                    topic=channel.topic,
                    schema_name=schema.name if schema else "",
                    log_time_ns=msg.log_time,
                    publish_time_ns=msg.publish_time,
                    sequence=msg.sequence,
                    message=decoded,
                )
        except _READ_ERRORS as e:
            raise _read_error(path, "cannot decode messages", e) from None


def channel_counts(path: str | os.PathLike[str]) -> dict[str, int]:
    """Topic -> message count of a finished log, from its summary's statistics (one
    streaming pass over the records when the summary has none). Topics with several
    channels are summed."""
    f, reader = _open_finished(path)
    with f:
        try:
            summary = reader.get_summary()
            counts: dict[str, int] = {}
            if summary is not None and summary.statistics is not None:
                for cid, ch in summary.channels.items():
                    n = summary.statistics.channel_message_counts.get(cid, 0)
                    counts[ch.topic] = counts.get(ch.topic, 0) + n
                return counts
            f.seek(0)
            reader = make_reader(f, validate_crcs=True)
            for _schema, channel, _msg in reader.iter_messages(log_time_order=False):
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
            return counts
        except _READ_ERRORS as e:
            raise _read_error(path, "cannot read the channels", e) from None


def read_metadata(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    """The log's metadata records by name (a later record of the same name wins)."""
    f, reader = _open_finished(path)
    with f:
        try:
            return {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except _READ_ERRORS as e:
            raise _read_error(path, "cannot read metadata", e) from None


def run_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The run record LogWriter writes: ``config`` (dict), ``seed`` (int | None),
    ``software_version`` (str), plus the other keys as strings.

    Raises:
        LogFormatError: the log has no ``strata.run`` metadata (not written by Strata).
    """
    meta = read_metadata(path)
    if RUN_METADATA_NAME not in meta:
        raise LogFormatError(f"{path}: no {RUN_METADATA_NAME!r} metadata; not a Strata log?")
    run: dict[str, Any] = dict(meta[RUN_METADATA_NAME])
    try:
        run["config"] = json.loads(run.get("config") or "{}")
    except json.JSONDecodeError as e:
        raise LogFormatError(f"{path}: the run config is not valid JSON: {e}") from None
    if not isinstance(run["config"], dict):
        raise LogFormatError(f"{path}: the run config is not a JSON object")
    seed = run.get("seed", "")
    try:
        run["seed"] = int(seed) if seed not in ("", None) else None
    except ValueError:
        raise LogFormatError(f"{path}: the run seed {seed!r} is not an integer") from None
    return run


def time_base(path: str | os.PathLike[str]) -> str:
    """What the log's message times count: ``"robot"`` (a simulated run: the simulated
    clock's ns from its start) or ``"wall"`` (Unix ns; also every log that does not say,
    as Strata's logs were before the time base)."""
    meta = read_metadata(path)
    for name in (TIME_METADATA_NAME, RUN_METADATA_NAME):
        base = meta.get(name, {}).get("time_base")
        if base in ("robot", "wall"):
            return base
    return "wall"


def wall_times(path: str | os.PathLike[str]) -> dict[tuple[str, int], tuple[int, int]]:
    """(topic, sequence) -> (wall log time, wall publish time), ns, of a robot-time log
    (its ``strata.wall_times`` attachment); empty for a wall-time log, or one whose
    recorder did not finish it (the attachment is written last)."""
    import io

    import numpy as np

    f, reader = _open_finished(path)
    with f:
        try:
            summary = reader.get_summary()
            topics = {cid: ch.topic for cid, ch in (summary.channels if summary else {}).items()}
            for att in reader.iter_attachments():
                if att.name != WALL_TIMES_NAME:
                    continue
                t = np.load(io.BytesIO(att.data), allow_pickle=False)
                return {
                    (topics.get(int(c), "?"), int(s)): (int(lt), int(pt))
                    for c, s, lt, pt in zip(
                        t["channel"], t["sequence"], t["log_time"], t["publish_time"], strict=True
                    )
                }
        except (*_READ_ERRORS, KeyError) as e:
            raise _read_error(path, "cannot read the wall times", e) from None
    return {}
