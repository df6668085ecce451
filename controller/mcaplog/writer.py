"""A thread-safe MCAP log writer for the recorder.

:class:`LogWriter` sits on the ``mcap`` library's :class:`mcap.writer.Writer`. It owns
the chunking itself (the library's own size trigger is disabled) so that it knows which
messages are on disk: a chunk is finished and handed to the operating system whenever
its message bytes pass ``chunk_size`` or ``flush_interval_s`` has gone by, so a crash
loses at most one chunk (about 1 MiB, or a second of a slow run).

Messages arrive from Zenoh callback threads. With ``queue_size > 0`` (the default)
:meth:`LogWriter.write` only puts the message on a bounded queue and returns at once; a
writer thread compresses and writes. A full queue drops the message and counts it
(:meth:`LogWriter.stats`), so a slow disk never stalls the bus. With ``queue_size=0`` a
write happens in the caller's thread under a lock.

Times are integer nanoseconds (``log_time_ns``, ``publish_time_ns``), on whatever
clock the caller uses; ``time_base`` names it in the run metadata: ``"wall"`` (Unix
time: a real robot) or ``"robot"`` (the simulator's clock: the recorder of a simulated
run, which keeps the wall times beside them, see :mod:`controller.peers.recorder_peer`).

Over 400 lines: the chunking, the queue and its writer thread, and the counters are
one object's invariants (which messages are on disk), kept in one class.
"""

from __future__ import annotations

import json
import logging
import numbers
import os
import platform
import queue
import signal
import threading
import time
import tomllib
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType, TracebackType
from typing import IO, Any

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as McapWriter

from controller.mcaplog.errors import LogError, LogFileError, LogWriterClosedError
from hal.coerce import Section, to_plain

logger = logging.getLogger(__name__)

#: Name of the metadata record that holds the run's config, seed and software version.
RUN_METADATA_NAME = "strata.run"

#: The ``time_base`` values: what a log's message times count.
TIME_BASES = ("wall", "robot")

#: Name of the metadata record a recorder writes at the end: both clocks' spans.
TIME_METADATA_NAME = "strata.time"

#: Bytes a Message record adds around its payload inside a chunk:
#: opcode (1) + record length (8) + channel id (2) + sequence (4) + log and publish time (16).
MESSAGE_RECORD_OVERHEAD = 31

_COMPRESSIONS = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
    "": CompressionType.NONE,
}
_U64_MAX = 2**64 - 1
_U32_MAX = 2**32 - 1


class LogUsageError(LogError, ValueError):
    """A LogWriter method got an argument it cannot write (unknown channel, bad time)."""


def software_version() -> str:
    """Strata's version: the installed distribution's, else the worktree's pyproject."""
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("strata")
    except PackageNotFoundError:
        pass
    # Running from a source tree (tests, ``python -m``) without ``pip install -e``.
    pyproject = Path(__file__).resolve().parents[2] / "pyproject.toml"
    try:
        with pyproject.open("rb") as f:
            return str(tomllib.load(f)["project"]["version"]) + "+source"
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return "unknown"


@dataclass(frozen=True)
class WriterStats:
    """Counters of a :class:`LogWriter`, a snapshot.

    ``messages_flushed`` counts messages inside chunks already handed to the operating
    system: these survive a SIGKILL of the writing process (not a power cut unless
    ``fsync=True``). ``messages_dropped`` counts messages refused because the queue was
    full; ``dropped_after_close`` those that came after (or raced with) ``close()``.
    """

    messages_received: int
    messages_written: int
    messages_flushed: int
    messages_dropped: int
    dropped_after_close: int
    chunks_written: int
    bytes_on_disk: int
    queue_high_water: int
    dropped_by_channel: dict[int, int] = field(default_factory=dict)


@dataclass
class _FlushRequest:
    done: threading.Event = field(default_factory=threading.Event)


_STOP = object()


class LogWriter:
    """Writes one MCAP log file; safe to call from many threads.

    Args:
        path: the file to create (truncated if it exists).
        chunk_size: message bytes per chunk before it is compressed and written, in bytes.
        compression: ``"zstd"`` (default), ``"lz4"`` or ``"none"``.
        queue_size: capacity of the write queue in messages; 0 writes synchronously.
        queue_max_bytes: the queue also refuses a message that would take the payload
            bytes it holds past this (bytes), so a stalled disk cannot exhaust memory.
        flush_interval_s: a chunk older than this (seconds) is written even if small.
        config: the run's merged configuration, stored as JSON in the run metadata.
        seed: the run's seed, stored in the run metadata.
        metadata: further metadata records, ``{name: {key: value}}``.
        profile: the MCAP header profile (empty for Strata's protobuf logs).
        fsync: ``os.fsync`` after every chunk (survives power loss; slower).
        time_base: what the message times count, ``"wall"`` (Unix ns) or ``"robot"``
            (the simulator's ns since its start); stored in the run metadata.

    Raises:
        LogFileError: the file cannot be created.
        LogUsageError: a bad argument.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size: int = 1024 * 1024,
        compression: str = "zstd",
        queue_size: int = 4096,
        queue_max_bytes: int = 256 * 1024 * 1024,
        flush_interval_s: float = 1.0,
        config: Section | Mapping[str, Any] | None = None,
        seed: int | None = None,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        profile: str = "",
        fsync: bool = False,
        time_base: str = "wall",
    ) -> None:
        if time_base not in TIME_BASES:
            raise LogUsageError(
                f"time_base must be one of {', '.join(TIME_BASES)}; got {time_base!r}"
            )
        if not isinstance(chunk_size, int) or chunk_size <= 0:
            raise LogUsageError(f"chunk_size must be a positive int of bytes, got {chunk_size!r}")
        if compression not in _COMPRESSIONS:
            raise LogUsageError(f"compression must be one of zstd, lz4, none; got {compression!r}")
        if not isinstance(queue_size, int) or queue_size < 0:
            raise LogUsageError(f"queue_size must be an int >= 0, got {queue_size!r}")
        if not isinstance(queue_max_bytes, int) or queue_max_bytes <= 0:
            raise LogUsageError(f"queue_max_bytes must be a positive int, got {queue_max_bytes!r}")
        if not flush_interval_s > 0:
            raise LogUsageError(f"flush_interval_s must be > 0 s, got {flush_interval_s!r}")
        self.path = Path(path)
        self._chunk_size = chunk_size
        self._flush_interval_ns = int(flush_interval_s * 1e9)
        self._fsync = fsync
        try:
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as e:
            raise LogFileError(f"cannot create log {self.path}: {e.strerror or e}") from None
        # The library's size trigger is disabled: we finish chunks ourselves so that we
        # know which messages are on disk.
        self._mcap = McapWriter(
            self._file, chunk_size=2**62, compression=_COMPRESSIONS[compression]
        )
        self._lock = threading.Lock()
        # per thread: inside the writer's lock, from before its acquire to after its
        # release, so that a signal handler running in this thread between any two
        # bytecodes of a write (even between the acquire and the mark) defers closing
        # instead of deadlocking on the lock its own thread holds
        self._inside = threading.local()
        self._after_close: Callable[[], None] | None = None
        # Re-entrant: a signal handler that closes the file can land while this thread
        # holds it (updating a counter in write()); a plain Lock deadlocked there.
        self._count_lock = threading.RLock()
        self._close_lock = threading.Lock()
        self._closing = False
        self._closed = False
        self._close_pending = False
        self._failure: BaseException | None = None
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[tuple[str, int, str, tuple[tuple[str, str], ...]], int] = {}
        self._channel_ids: set[int] = set()
        self._pending_bytes = 0
        self._pending_msgs = 0
        self._chunk_started_ns = time.monotonic_ns()
        self._received = 0
        self._written = 0
        self._flushed = 0
        self._dropped = 0
        self._dropped_after_close = 0
        self._dropped_by_channel: dict[int, int] = {}
        self._chunks = 0
        self._high_water = 0
        self._queued_bytes = 0
        self._queue_max_bytes = queue_max_bytes
        try:
            self._mcap.start(
                profile=profile, library=f"strata/{software_version()} {LIBRARY_IDENTIFIER}"
            )
            run = {
                "software_version": software_version(),
                "python": platform.python_version(),
                "seed": "" if seed is None else str(seed),
                "config": json.dumps(to_plain(config or {}), sort_keys=True, default=str),
                "started_unix_ns": str(time.time_ns()),
                "time_base": time_base,
            }
            self._mcap.add_metadata(RUN_METADATA_NAME, run)
            for name, data in (metadata or {}).items():
                self._mcap.add_metadata(str(name), {str(k): str(v) for k, v in data.items()})
            self._file.flush()
        except OSError as e:
            self._file.close()
            raise LogFileError(f"cannot write log {self.path}: {e.strerror or e}") from None
        self._queue: queue.Queue[Any] | None = None
        self._thread: threading.Thread | None = None
        if queue_size > 0:
            self._queue = queue.Queue(maxsize=queue_size)
            self._thread = threading.Thread(
                target=self._run, name=f"mcap-writer:{self.path.name}", daemon=True
            )
            self._thread.start()
        logger.info(
            "logging to %s (chunks of %d B, %s, queue %d)",
            self.path,
            chunk_size,
            compression,
            queue_size,
        )

    # -- registration ---------------------------------------------------------------

    def add_channel(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        """Register a channel (and its schema, once per distinct schema); return its id.

        ``schema_encoding`` is e.g. ``"protobuf"`` with ``schema_data`` a serialized
        FileDescriptorSet; an empty ``schema_name`` means no schema (schema id 0).
        Registering the same channel again returns the same id.
        """
        if not isinstance(topic, str) or not topic:
            raise LogUsageError(f"topic must be a non-empty str, got {topic!r}")
        meta = tuple(sorted((str(k), str(v)) for k, v in (metadata or {}).items()))
        with self._locked():
            if self._closing:
                raise LogWriterClosedError(f"log {self.path} is closed; cannot add {topic!r}")
            schema_id = 0
            if schema_name or schema_encoding or schema_data:
                skey = (schema_name, schema_encoding, bytes(schema_data))
                schema_id = self._schemas.get(skey, 0)
                if schema_id == 0:
                    schema_id = self._mcap.register_schema(
                        schema_name, schema_encoding, bytes(schema_data)
                    )
                    self._schemas[skey] = schema_id
            ckey = (topic, schema_id, message_encoding, meta)
            channel_id = self._channels.get(ckey)
            if channel_id is None:
                channel_id = self._mcap.register_channel(
                    topic, message_encoding, schema_id, dict(meta)
                )
                self._channels[ckey] = channel_id
                self._channel_ids.add(channel_id)
                logger.debug("channel %d: %s (%s)", channel_id, topic, schema_name or "no schema")
            return channel_id

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a metadata record ``name`` with string keys and values."""
        with self._locked():
            if self._closing:
                raise LogWriterClosedError(f"log {self.path} is closed")
            self._mcap.add_metadata(str(name), {str(k): str(v) for k, v in data.items()})

    def add_attachment(
        self, name: str, media_type: str, data: bytes, log_time_ns: int = 0, create_time_ns: int = 0
    ) -> None:
        """Attach a file (e.g. the config TOML); times in integer nanoseconds."""
        with self._locked():
            if self._closing:
                raise LogWriterClosedError(f"log {self.path} is closed")
            self._mcap.add_attachment(create_time_ns, log_time_ns, name, media_type, bytes(data))

    # -- messages -----------------------------------------------------------------

    def write(
        self,
        channel_id: int,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int,
        sequence: int = 0,
    ) -> bool:
        """Log one message: the very bytes given, under ``channel_id``.

        Returns True if the message was accepted, False if it was dropped (queue full, or
        the writer is closed or failed); drops are counted in :meth:`stats`. Never blocks
        for long: in queued mode it only enqueues.

        Raises:
            LogUsageError: unknown channel, or times / sequence not unsigned integers.
        """
        if channel_id not in self._channel_ids:
            raise LogUsageError(f"unknown channel id {channel_id!r}; register it with add_channel")
        # Fast path for plain ints; anything else (numpy ints, bad values) is checked fully.
        if not (type(log_time_ns) is int and 0 <= log_time_ns <= _U64_MAX):
            log_time_ns = _as_uint(log_time_ns, "log_time_ns", _U64_MAX)
        if not (type(publish_time_ns) is int and 0 <= publish_time_ns <= _U64_MAX):
            publish_time_ns = _as_uint(publish_time_ns, "publish_time_ns", _U64_MAX)
        if not (type(sequence) is int and 0 <= sequence <= _U32_MAX):
            sequence = _as_uint(sequence, "sequence", _U32_MAX)
        if not isinstance(data, bytes):
            # A caller may reuse its buffer once we return, so keep our own copy.
            data = bytes(data)
        if self._closing or self._failure is not None:
            with self._count_lock:
                self._dropped_after_close += 1
            return False
        item = (channel_id, data, log_time_ns, publish_time_ns, sequence)
        if self._queue is None:
            # The lock by hand, not through _locked(): this is the hot path.
            self._inside.on = True
            self._lock.acquire()
            try:
                if self._closing:
                    with self._count_lock:
                        self._dropped_after_close += 1
                    return False
                self._received += 1
                self._write_locked(*item)
            finally:
                self._lock.release()
                self._inside.on = False
            self._close_if_pending()
            return True
        # queued: the queue's own lock is no more reentrant than ours (a signal handler
        # closing in this thread while put_nowait holds it would wait on it for ever)
        self._inside.on = True
        try:
            ok = self._enqueue(item)
        finally:
            self._inside.on = False
        self._close_if_pending()
        return ok

    def _close_if_pending(self) -> None:
        """A close a signal handler deferred (this thread was inside the writer), now,
        then what the signal does next (it may raise)."""
        if self._close_pending and threading.current_thread() is threading.main_thread():
            self._close_pending = False
            then, self._after_close = self._after_close, None
            try:
                self.close()
            except LogError as e:
                logger.error("%s", e)
            if then is not None:
                then()

    def _enqueue(self, item: tuple[int, bytes, int, int, int]) -> bool:
        channel_id, data = item[0], item[1]
        n_bytes = len(data)
        with self._count_lock:
            over = self._queued_bytes + n_bytes > self._queue_max_bytes
            if not over:
                self._queued_bytes += n_bytes
        try:
            if over:
                raise queue.Full
            self._queue.put_nowait(item)
        except queue.Full:
            with self._count_lock:
                if not over:
                    self._queued_bytes -= n_bytes
                self._dropped += 1
                self._dropped_by_channel[channel_id] = (
                    self._dropped_by_channel.get(channel_id, 0) + 1
                )
                n = self._dropped
            if n == 1 or n % 1000 == 0:
                logger.warning(
                    "log %s: write queue full, %d message(s) dropped so far", self.path, n
                )
            return False
        with self._count_lock:
            self._received += 1
            depth = self._queue.qsize()
            if depth > self._high_water:
                self._high_water = depth
        return True

    def flush(self) -> WriterStats:
        """Write every message accepted so far to disk (ends the current chunk).

        Returns the stats after the flush; ``messages_flushed`` then counts every message
        accepted before the call.
        """
        if self._queue is not None and not self._closing:
            request = _FlushRequest()
            self._inside.on = True  # as in write(): the queue's lock
            try:
                self._queue.put(request)
            finally:
                self._inside.on = False
            self._close_if_pending()
            while not request.done.wait(0.05):
                if self._thread is None or not self._thread.is_alive():
                    break
        else:
            with self._locked():
                if not self._closed:
                    self._flush_chunk_locked()
        if self._failure is not None:
            raise LogFileError(f"log {self.path}: writing failed: {self._failure}")
        return self.stats()

    def stats(self) -> WriterStats:
        """A snapshot of the counters (see :class:`WriterStats`)."""
        with self._count_lock:
            try:
                size = self._file.tell() if not self._file.closed else self.path.stat().st_size
            except (OSError, ValueError):
                size = 0
            return WriterStats(
                messages_received=self._received,
                messages_written=self._written,
                messages_flushed=self._flushed,
                messages_dropped=self._dropped,
                dropped_after_close=self._dropped_after_close,
                chunks_written=self._chunks,
                bytes_on_disk=size,
                queue_high_water=self._high_water,
                dropped_by_channel=dict(self._dropped_by_channel),
            )

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has finished the file."""
        return self._closed

    def close(self) -> WriterStats:
        """Drain the queue, finish the file (summary, footer) and close it. Idempotent.

        Logs the final counters, with a warning if any message was dropped.

        Raises:
            LogFileError: the writer thread or the final write failed (the file is then
                probably unfinished; ``strata log recover`` salvages it).
        """
        with self._close_lock:
            if self._closed:
                return self.stats()
            self._closing = True
            if self._queue is not None and self._thread is not None:
                self._queue.put(_STOP)
                self._thread.join()
                # Anything still queued raced with close(): it will not be written.
                while True:
                    try:
                        item = self._queue.get_nowait()
                    except queue.Empty:
                        break
                    if isinstance(item, tuple):
                        with self._count_lock:
                            self._received -= 1
                            self._dropped_after_close += 1
                    elif isinstance(item, _FlushRequest):
                        item.done.set()
            error = self._failure
            with self._locked():
                try:
                    if error is None:
                        self._flush_chunk_locked()
                        self._mcap.finish()
                        self._file.flush()
                        if self._fsync:
                            os.fsync(self._file.fileno())
                except OSError as e:
                    error = e
                finally:
                    self._file.close()
                    self._closed = True
        st = self.stats()
        logger.info(
            "closed log %s: %d messages in %d chunks, %d bytes",
            self.path,
            st.messages_flushed,
            st.chunks_written,
            st.bytes_on_disk,
        )
        if st.messages_dropped or st.dropped_after_close:
            logger.warning(
                "log %s: %d message(s) dropped (queue full), %d after close; by channel %s",
                self.path,
                st.messages_dropped,
                st.dropped_after_close,
                st.dropped_by_channel,
            )
        if error is not None:
            raise LogFileError(f"log {self.path} was not finished: {error}")
        return st

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- internals ---------------------------------------------------------------

    @contextmanager
    def _locked(self) -> Iterator[None]:
        # Marked inside (self._inside) so that a signal handler running in this same
        # thread (between two bytecodes of a write) defers closing instead of deadlocking.
        self._inside.on = True
        self._lock.acquire()
        try:
            yield
        finally:
            self._lock.release()
            self._inside.on = False
        self._close_if_pending()

    def _write_locked(
        self, channel_id: int, data: bytes, log_time_ns: int, publish_time_ns: int, sequence: int
    ) -> None:
        self._mcap.add_message(
            channel_id=channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=publish_time_ns,
            sequence=sequence,
        )
        self._written += 1
        self._pending_msgs += 1
        self._pending_bytes += len(data) + MESSAGE_RECORD_OVERHEAD
        if (
            self._pending_bytes >= self._chunk_size
            or time.monotonic_ns() - self._chunk_started_ns >= self._flush_interval_ns
        ):
            self._flush_chunk_locked()

    def _flush_chunk_locked(self) -> None:
        if self._pending_msgs:
            self._mcap.flush()  # finishes the chunk and flushes the stream
            if self._fsync:
                os.fsync(self._file.fileno())
            with self._count_lock:
                self._flushed += self._pending_msgs
                self._chunks += 1
        self._pending_msgs = 0
        self._pending_bytes = 0
        self._chunk_started_ns = time.monotonic_ns()

    def _run(self) -> None:
        assert self._queue is not None
        q = self._queue
        timeout = self._flush_interval_ns / 1e9
        while True:
            try:
                item = q.get(timeout=timeout)
            except queue.Empty:
                # Idle: do not keep a small chunk in memory for long.
                with self._locked():
                    if self._pending_msgs and self._failure is None:
                        self._safe(self._flush_chunk_locked)
                continue
            # Take what else is waiting, so the lock is taken once per batch.
            batch = [item]
            while len(batch) < 256:
                try:
                    batch.append(q.get_nowait())
                except queue.Empty:
                    break
            stop = False
            taken = sum(len(it[1]) for it in batch if isinstance(it, tuple))
            with self._count_lock:
                self._queued_bytes -= taken
            with self._locked():
                for it in batch:
                    if it is _STOP:
                        stop = True
                    elif isinstance(it, _FlushRequest):
                        if self._failure is None:
                            self._safe(self._flush_chunk_locked)
                        it.done.set()
                    elif self._failure is None and not stop:
                        self._safe(self._write_locked, *it)
                    else:
                        # Raced with close(), or the disk failed: not written.
                        with self._count_lock:
                            self._received -= 1
                            self._dropped_after_close += 1
            if stop:
                return

    def _safe(self, fn: Callable[..., None], *args: Any) -> None:
        try:
            fn(*args)
        except Exception as e:  # noqa: BLE001 - a disk error must not kill the thread silently
            logger.error("log %s: write failed, recording stops: %s", self.path, e)
            self._failure = e

    def _close_from_signal(self, then: Callable[[], None]) -> None:
        """Close now and run ``then`` (what the signal does next: raise, or the previous
        handler), or, if this thread is inside the writer (its lock or the queue's, which
        it would wait on for ever), both as soon as the write in progress is complete:
        the message is written and counted whole, then the file finished, then ``then``."""
        if getattr(self._inside, "on", False) and not self._closing:
            self._close_pending = True
            self._after_close = then
            return
        if not self._closing:
            try:
                self.close()
            except LogError as e:
                logger.error("%s", e)
        then()


def _as_uint(value: Any, name: str, limit: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise LogUsageError(f"{name} must be an integer (nanoseconds), got {value!r}")
    value = int(value)
    if not 0 <= value <= limit:
        raise LogUsageError(f"{name} must be in [0, {limit}], got {value}")
    return value


def install_signal_handlers(
    writer: LogWriter,
    signals: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM),
) -> Callable[[], None]:
    """Make SIGINT / SIGTERM finish ``writer``'s file, then stop the program as before.

    The handler closes the writer, then calls the previous handler if it was a Python
    function; otherwise it raises KeyboardInterrupt (SIGINT) or ``SystemExit(128 + n)``
    (other signals), as an unhandled signal would have stopped the process. Must be
    called from the main thread. Returns a function restoring the previous handlers.
    """
    if threading.current_thread() is not threading.main_thread():
        raise LogUsageError("install_signal_handlers must be called from the main thread")
    previous: dict[int, Any] = {}

    def handler(signum: int, frame: FrameType | None) -> None:
        logger.warning("signal %d: finishing log %s", signum, writer.path)
        writer._close_from_signal(lambda: after(signum, frame))

    def after(signum: int, frame: FrameType | None) -> None:
        prev = previous.get(signum)
        if callable(prev):
            prev(signum, frame)
        elif prev == signal.SIG_IGN:
            return
        elif signum == signal.SIGINT:
            raise KeyboardInterrupt
        else:
            raise SystemExit(128 + signum)

    for sig in signals:
        previous[int(sig)] = signal.signal(sig, handler)

    def restore() -> None:
        for signum, prev in previous.items():
            signal.signal(signum, prev if prev is not None else signal.SIG_DFL)

    return restore
