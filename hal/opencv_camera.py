"""A camera read through OpenCV's ``cv2.VideoCapture``: a V4L2 device index, a video
file or a stream URL.

Frames come out as RGB (OpenCV delivers BGR), stamped with ``time.time_ns()`` taken
right after the grab. When the device drops (a read fails), the capture is reopened
with backoff for up to ``reconnect_timeout_s`` before :class:`CameraError`. A file is
rewound at its end when ``loop`` is set (a recorded donut image played back for the
vision), otherwise its end counts as a drop and it is reopened from the start.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import cv2
import numpy as np

from hal.camera import Camera, CameraModel, OmniMirrorModel, PinholeModel, now_ns
from hal.errors import CameraError, ConfigError

log = logging.getLogger(__name__)


def parse_source(source: int | str) -> int | str:
    """A device index stays an int ("0" becomes 0); anything else is a path or URL."""
    if isinstance(source, bool):
        raise ConfigError(f"camera source must be a device index, path or URL, got {source!r}")
    if isinstance(source, int):
        if source < 0:
            raise ConfigError(f"camera device index must be >= 0, got {source}")
        return source
    if isinstance(source, str) and source.strip():
        s = source.strip()
        return int(s) if s.isdigit() else s
    raise ConfigError(f"camera source must be a device index, path or URL, got {source!r}")


def model_from_config(d: dict[str, Any]) -> CameraModel:
    """A camera model from a config table.

    ``model = "omni"``: width, height, cx, cy (mirror centre, px), radius_px (mirror
    radius, px), f_px, mirror_height_m, xi. ``model = "pinhole"``: width, height,
    hfov_deg, vfov_deg, tilt_deg.
    """
    kind = d.get("model", "pinhole")
    try:
        w, h = int(d["width"]), int(d["height"])
        if kind == "omni":
            return OmniMirrorModel(
                w,
                h,
                float(d.get("cx", w / 2)),
                float(d.get("cy", h / 2)),
                float(d["radius_px"]),
                float(d["f_px"]),
                float(d["mirror_height_m"]),
                float(d["xi"]),
            )
        if kind == "pinhole":
            return PinholeModel.from_fov(
                w, h, float(d["hfov_deg"]), float(d["vfov_deg"]), float(d.get("tilt_deg", 0.0))
            )
    except KeyError as exc:
        raise ConfigError(
            f"camera {kind} model needs {exc.args[0]!r}; got keys {sorted(d)}"
        ) from None
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"bad camera model settings {d!r}: {exc}") from None
    raise ConfigError(f"camera model must be 'omni' or 'pinhole', got {kind!r}")


class OpenCVCamera(Camera):
    """``cv2.VideoCapture`` behind the :class:`hal.camera.Camera` contract.

    source: device index, file path or URL. The delivered image must match the model's
    size (a device is asked for it on connect); a mismatch is a :class:`CameraError`,
    not a silent resize, because the model's geometry (mirror centre and radius, focal
    lengths) is in the pixels of that size. With ``resize`` set, frames are scaled to the
    model's size instead (area averaging) and the model's pixels are the scaled ones.
    ``crop = (x, y, w, h)`` (capture pixels) is cut out first: a square around an omni
    mirror keeps the mirror round when a 4:3 image is scaled to a square model.
    """

    def __init__(
        self,
        name: str,
        model: CameraModel,
        source: int | str,
        *,
        loop: bool = False,
        fps: float | None = None,
        resize: bool = False,
        crop: tuple[int, int, int, int] | None = None,
        reconnect_timeout_s: float = 2.0,
        reconnect_backoff_s: float = 0.05,
    ) -> None:
        super().__init__(name, model)
        self.source = parse_source(source)
        self.loop = loop
        self.resize = resize
        if crop is not None:
            try:
                x, y, w, h = (int(v) for v in crop)
            except (TypeError, ValueError):
                raise ConfigError(
                    f"camera {name!r}: crop must be [x, y, w, h], got {crop!r}"
                ) from None
            if x < 0 or y < 0 or w <= 0 or h <= 0:
                raise ConfigError(f"camera {name!r}: crop must be inside the image, got {crop!r}")
            crop = (x, y, w, h)
        self.crop = crop
        self.fps = fps
        if reconnect_timeout_s < 0 or reconnect_backoff_s <= 0:
            raise ConfigError("reconnect_timeout_s must be >= 0 and reconnect_backoff_s > 0")
        self.reconnect_timeout_s = reconnect_timeout_s
        self.reconnect_backoff_s = reconnect_backoff_s
        self.reconnects = 0
        self._cap: cv2.VideoCapture | None = None

    @classmethod
    def from_config(cls, name: str, d: dict[str, Any]) -> OpenCVCamera:
        """From a config table: ``source`` plus the model keys of
        :func:`model_from_config`, optional ``loop``, ``fps``, ``resize``,
        ``crop``, ``reconnect_timeout_s``."""
        if "source" not in d:
            raise ConfigError(f"camera {name!r} needs a 'source' (device index, file or URL)")
        return cls(
            name,
            model_from_config(d),
            d["source"],
            loop=bool(d.get("loop", False)),
            fps=d.get("fps") or None,
            resize=bool(d.get("resize", False)),
            crop=d.get("crop") or None,
            reconnect_timeout_s=float(d.get("reconnect_timeout_s", 2.0)),
        )

    # -- hooks ------------------------------------------------------------------------
    def _connect(self) -> None:
        self._cap = self._open()
        if self._cap is None:
            raise CameraError(f"camera {self.name!r}: cannot open {self.source!r}")

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _read(self) -> tuple[np.ndarray, int]:
        image, stamp = self._grab()
        if image is None and isinstance(self.source, str) and self.loop and self._cap is not None:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            image, stamp = self._grab()
        if image is None:
            image, stamp = self._reconnect()
        m = self.model
        if self.crop is not None:
            x, y, w, h = self.crop
            if y + h > image.shape[0] or x + w > image.shape[1]:
                raise CameraError(
                    f"camera {self.name!r}: crop {list(self.crop)} is outside the "
                    f"{image.shape[1]}x{image.shape[0]} image"
                )
            image = image[y : y + h, x : x + w]
        if self.resize and image.shape[:2] != (m.height, m.width):
            image = cv2.resize(image, (m.width, m.height), interpolation=cv2.INTER_AREA)
        if image.shape[:2] != (m.height, m.width):
            raise CameraError(
                f"camera {self.name!r} delivers {image.shape[1]}x{image.shape[0]}, "
                f"its model says {m.width}x{m.height}; fix the model or the device"
            )
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
        else:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        return np.ascontiguousarray(image), stamp

    # -- internals --------------------------------------------------------------------
    def _open(self) -> cv2.VideoCapture | None:
        cap = cv2.VideoCapture(self.source)
        if not cap.isOpened():
            cap.release()
            return None
        if isinstance(self.source, int) and not self.resize:  # a device: ask for the model's size
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.model.width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.model.height)
            if self.fps:
                cap.set(cv2.CAP_PROP_FPS, float(self.fps))
        return cap

    def _grab(self) -> tuple[np.ndarray | None, int]:
        cap = self._cap
        if cap is None:
            return None, 0
        ok = cap.grab()
        stamp = now_ns()  # right after the grab: the closest we get to the exposure
        if not ok:
            return None, stamp
        ok, image = cap.retrieve()
        return (image if ok and image is not None else None), stamp

    def _reconnect(self) -> tuple[np.ndarray, int]:
        log.warning("camera %r: read from %r failed; reconnecting", self.name, self.source)
        end = time.monotonic() + self.reconnect_timeout_s
        backoff = self.reconnect_backoff_s
        while True:
            self._close()
            self._cap = self._open()
            if self._cap is not None:
                image, stamp = self._grab()
                if image is not None:
                    self.reconnects += 1
                    log.info("camera %r: reconnected to %r", self.name, self.source)
                    return image, stamp
            if time.monotonic() + backoff > end:
                raise CameraError(
                    f"camera {self.name!r}: {self.source!r} gives no frames "
                    f"(reconnect tried for {self.reconnect_timeout_s:.1f} s)"
                )
            time.sleep(backoff)
            backoff = min(backoff * 2, 1.0)
