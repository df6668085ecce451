"""The project's exception tree.

Every error Strata raises on purpose derives from :class:`StrataError` and also from
the standard exception it resembles, so callers can catch either.
"""

from __future__ import annotations


class StrataError(Exception):
    """Root of every error Strata raises on purpose."""


class ConfigError(StrataError, ValueError):
    """A configuration value is missing, of the wrong type or out of range."""


class NotConnectedError(StrataError, RuntimeError):
    """A device was used before ``connect()`` or after ``close()``."""


class BackendNotFoundError(StrataError, LookupError):
    """No backend of that name is registered."""


class CameraError(StrataError, OSError):
    """A camera could not deliver a frame."""


class DriveError(StrataError, RuntimeError):
    """The wheel drive refused or failed a request."""


class DriveFaultError(DriveError):
    """The drive is in a fault state and refuses torque until re-armed."""


class InvalidCommandError(DriveError, ValueError):
    """A torque command was not a finite number."""


class DriveTimeoutError(DriveError, TimeoutError):
    """The drive did not answer in time (for instance no heartbeat at start-up)."""
