"""Camera interface: one abstract class, two camera models, one frame type.

Image coordinates: u to the right, v down, in pixels; (0, 0) is the top-left corner
of the top-left pixel. Times are integer nanoseconds of ``time.time_ns()``.
"""

from __future__ import annotations

import abc
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from hal.errors import CameraError, ConfigError, NotConnectedError


@dataclass(frozen=True)
class PinholeModel:
    """A pinhole camera: focal lengths and principal point in pixels.

    ``tilt_deg`` is the downward tilt of the optical axis from the horizontal
    (documentation of the mounting; projection itself is in the camera frame).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    tilt_deg: float = 0.0
    kind: str = field(default="pinhole", init=False)

    @classmethod
    def from_fov(
        cls, width: int, height: int, hfov_deg: float, vfov_deg: float, tilt_deg: float = 0.0
    ) -> PinholeModel:
        """Build from image size and horizontal / vertical fields of view in degrees."""
        if width <= 0 or height <= 0:
            raise ConfigError(f"camera size must be positive, got {width}x{height}")
        if not (0 < hfov_deg < 180 and 0 < vfov_deg < 180):
            raise ConfigError(
                f"field of view must be in (0, 180) degrees, got {hfov_deg}, {vfov_deg}"
            )
        fx = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
        fy = (height / 2) / math.tan(math.radians(vfov_deg) / 2)
        return cls(width, height, fx, fy, width / 2, height / 2, tilt_deg)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project Nx3 points in the camera frame (x right, y down, z forward, metres)
        to Nx2 pixel coordinates. Points behind the camera give NaN."""
        p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
        z = np.where(p[:, 2] > 1e-9, p[:, 2], np.nan)
        return np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "tilt_deg": self.tilt_deg,
        }


@dataclass(frozen=True)
class OmniMirrorModel:
    """An omnidirectional camera looking up into a hyperbolic mirror (ALGORITHM.md 7).

    A floor point at horizontal distance ``rho`` (metres) from the mirror axis, with the
    mirror's viewpoint at height ``mirror_height_m``, appears at image radius
    ``r = f * rho / (H + xi * sqrt(rho^2 + H^2))`` pixels from the centre
    ``(cx, cy)``, at its true bearing. ``r`` saturates at ``f / xi`` (the horizon
    circle); ``radius_px`` is the usable mirror radius in the image.

    Bearing convention: a point straight ahead of the robot appears straight up in the
    image (smaller v); a point to the robot's left appears to the left (smaller u).
    """

    width: int
    height: int
    cx: float
    cy: float
    radius_px: float
    f_px: float
    mirror_height_m: float
    xi: float
    kind: str = field(default="omni", init=False)

    def __post_init__(self) -> None:
        if not 0.0 < self.xi < 1.0:
            raise ConfigError(f"omni mirror xi must be in (0, 1), got {self.xi}")
        if self.mirror_height_m <= 0 or self.f_px <= 0 or self.radius_px <= 0:
            raise ConfigError("omni mirror height, focal length and radius must be positive")

    def radius_of_distance(self, rho_m: np.ndarray | float) -> np.ndarray:
        """Image radius in pixels of a floor point ``rho_m`` metres from the axis."""
        rho = np.asarray(rho_m, dtype=float)
        h = self.mirror_height_m
        return cast(np.ndarray, self.f_px * rho / (h + self.xi * np.sqrt(rho**2 + h**2)))

    def distance_of_radius(self, r_px: np.ndarray | float) -> np.ndarray:
        """Inverse of :meth:`radius_of_distance` (NaN at or beyond the horizon circle)."""
        r = np.asarray(r_px, dtype=float)
        h, xi, f = self.mirror_height_m, self.xi, self.f_px
        # Solve f*rho = r*(h + xi*sqrt(rho^2 + h^2)) for rho >= k*h, with k = r / f:
        # (1 - k^2 xi^2) rho^2 - 2 k h rho + k^2 h^2 (1 - xi^2) = 0, larger root.
        k = r / f
        a = 1.0 - (k * xi) ** 2
        c = (k * h) ** 2 * (1.0 - xi**2)
        with np.errstate(invalid="ignore", divide="ignore"):
            rho = (k * h + np.sqrt(np.maximum((k * h) ** 2 - a * c, 0.0))) / a
            rho = np.where(a > 0, rho, np.nan)
        return rho

    def pixel_of(self, rho_m: np.ndarray | float, bearing_rad: np.ndarray | float) -> np.ndarray:
        """Pixel (u, v) of a floor point at distance ``rho_m`` and bearing ``bearing_rad``
        (robot frame, 0 = straight ahead, positive to the left)."""
        r = self.radius_of_distance(rho_m)
        b = np.asarray(bearing_rad, dtype=float)
        return np.stack([self.cx - r * np.sin(b), self.cy - r * np.cos(b)], axis=-1)

    def bearing_of_pixel(self, u: np.ndarray | float, v: np.ndarray | float) -> np.ndarray:
        """Bearing (robot frame, radians, positive to the left) of image point (u, v)."""
        return cast(
            np.ndarray, np.arctan2(self.cx - np.asarray(u, float), self.cy - np.asarray(v, float))
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "width": self.width,
            "height": self.height,
            "cx": self.cx,
            "cy": self.cy,
            "radius_px": self.radius_px,
            "f_px": self.f_px,
            "mirror_height_m": self.mirror_height_m,
            "xi": self.xi,
        }


CameraModel = PinholeModel | OmniMirrorModel


def camera_model_from_dict(d: dict[str, Any]) -> CameraModel:
    """Rebuild a camera model from :meth:`to_dict` output."""
    d = dict(d)
    kind = d.pop("kind", None)
    try:
        if kind == "pinhole":
            return PinholeModel(**d)
        if kind == "omni":
            return OmniMirrorModel(**d)
    except TypeError as exc:
        raise ConfigError(f"bad {kind} camera model fields: {exc}") from exc
    raise ConfigError(f"unknown camera model kind {kind!r} (expected 'pinhole' or 'omni')")


@dataclass(frozen=True)
class Frame:
    """One captured image.

    ``image`` is H x W x 3 uint8 RGB; ``stamp_ns`` the capture time
    (``time.time_ns()`` clock); ``seq`` counts this camera's frames from 0.
    """

    image: np.ndarray
    stamp_ns: int
    seq: int
    camera: str
    model: CameraModel


class Camera(abc.ABC):
    """A camera. Backends implement ``_connect``, ``_read`` and ``_close``.

    The base class owns the connection state, the sequence numbers and the checks
    on what a backend returns, so every backend behaves the same to its users.
    """

    def __init__(self, name: str, model: CameraModel) -> None:
        self.name = name
        self.model = model
        self._connected = False
        self._seq = 0
        self._lock = threading.Lock()

    # -- public API -----------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        if not self._connected:
            self._connect()
            self._connected = True

    def close(self) -> None:
        if self._connected:
            self._connected = False
            self._close()

    def __enter__(self) -> Camera:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def read(self) -> Frame:
        """Capture one frame. Raises :class:`NotConnectedError` before ``connect()``
        and :class:`CameraError` when the device cannot deliver."""
        if not self._connected:
            raise NotConnectedError(f"camera {self.name!r} is not connected; call connect() first")
        with self._lock:
            image, stamp_ns = self._read()
            image = np.asarray(image)
            m = self.model
            if image.dtype != np.uint8 or image.shape != (m.height, m.width, 3):
                raise CameraError(
                    f"camera {self.name!r} returned {image.shape} {image.dtype}, "
                    f"expected ({m.height}, {m.width}, 3) uint8"
                )
            frame = Frame(image, int(stamp_ns), self._seq, self.name, m)
            self._seq += 1
            return frame

    # -- backend hooks --------------------------------------------------------------
    @abc.abstractmethod
    def _connect(self) -> None: ...

    @abc.abstractmethod
    def _read(self) -> tuple[np.ndarray, int]:
        """Return (RGB image, capture time ns)."""

    @abc.abstractmethod
    def _close(self) -> None: ...


def now_ns() -> int:
    """The capture clock: wall time in integer nanoseconds."""
    return time.time_ns()
