"""Errors raised by the MCAP log tools.

They hang under :class:`hal.errors.StrataError` (and the standard type they resemble),
so a CLI can catch ``StrataError`` and print one clear line instead of a traceback.
"""

from __future__ import annotations

from hal.errors import StrataError


class LogError(StrataError):
    """Root of the log tools' errors."""


class LogFileError(LogError, OSError):
    """The log path is missing, is a directory or cannot be read or written."""


class LogFormatError(LogError, ValueError):
    """The file is not an MCAP file, or its records are corrupt (bad CRC, bad record)."""


class LogTruncatedError(LogFormatError):
    """The MCAP file ends before its footer: its writer was killed or the copy is short.

    ``offset`` is the byte offset just past the last complete top-level record.
    """

    def __init__(self, message: str, offset: int = 0) -> None:
        super().__init__(message)
        self.offset = offset


class LogWriterClosedError(LogError, RuntimeError):
    """A channel was added to a :class:`~controller.mcaplog.writer.LogWriter` after close()."""


class ReplayError(LogError, ValueError):
    """A replay that cannot be done as asked: unknown topics, a bad rate."""
