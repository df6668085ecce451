"""The MCAP layer under the recorder, and the log tools (``strata log info|recover``).

- :mod:`controller.mcaplog.writer`: :class:`LogWriter`, a thread-safe MCAP writer with
  bounded zstd chunks, run metadata, a bounded queue and signal-safe finishing.
- :mod:`controller.mcaplog.info`: what a log holds, for any MCAP file.
- :mod:`controller.mcaplog.recover`: rewrite an unfinished log from its complete chunks.
- :mod:`controller.mcaplog.reader`: iterate a log's messages, raw or decoded (protobuf).
"""

from controller.mcaplog.errors import (
    LogError,
    LogFileError,
    LogFormatError,
    LogTruncatedError,
    LogWriterClosedError,
)
from controller.mcaplog.writer import LogWriter, WriterStats, install_signal_handlers

__all__ = [
    "LogError",
    "LogFileError",
    "LogFormatError",
    "LogTruncatedError",
    "LogWriter",
    "LogWriterClosedError",
    "WriterStats",
    "install_signal_handlers",
]
