"""Colour segmentation of one image: is the blob there, where is its centroid, how big.

Pure OpenCV + numpy on RGB images; no bus, no simulator. Centroids are normalised
to [0, 1]: u = x / width, v = y / height with pixel centres at (i + 0.5), so the
centroid of the whole image is (0.5, 0.5).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from hal.errors import ConfigError

if TYPE_CHECKING:
    from controller.config import VisionConfig


@dataclass(frozen=True)
class BlobResult:
    visible: bool
    u: float = 0.0
    v: float = 0.0
    area_px: float = 0.0


@dataclass(frozen=True)
class ColourRange:
    """An HSV box in OpenCV's ranges (H 0-179, S and V 0-255)."""

    lo: tuple[int, int, int]
    hi: tuple[int, int, int]

    @classmethod
    def from_lists(cls, lo: Any, hi: Any, what: str) -> ColourRange:
        try:
            lo_t = tuple(int(x) for x in lo)
            hi_t = tuple(int(x) for x in hi)
        except (TypeError, ValueError):
            raise ConfigError(
                f"{what}: HSV bounds must be three integers, got {lo!r}, {hi!r}"
            ) from None
        if len(lo_t) != 3 or len(hi_t) != 3:
            raise ConfigError(f"{what}: HSV bounds must be three integers, got {lo!r}, {hi!r}")
        limits = (179, 255, 255)
        if any(not 0 <= a <= b <= m for a, b, m in zip(lo_t, hi_t, limits, strict=True)):
            raise ConfigError(f"{what}: need 0 <= lo <= hi <= (179, 255, 255), got {lo_t}, {hi_t}")
        return cls(lo_t, hi_t)  # type: ignore[arg-type]


class Segmenter:
    """Finds the goal and the ball in RGB images by HSV thresholds."""

    def __init__(self, goal: ColourRange, ball: ColourRange, min_area_px: int = 3) -> None:
        self.goal = goal
        self.ball = ball
        self.min_area_px = int(min_area_px)
        self._masks: dict[tuple[int, int, float, float, float], np.ndarray] = {}

    @classmethod
    def from_config(cls, vision_cfg: VisionConfig) -> Segmenter:
        return cls(
            ColourRange.from_lists(vision_cfg.goal_hsv_lo, vision_cfg.goal_hsv_hi, "vision.goal"),
            ColourRange.from_lists(vision_cfg.ball_hsv_lo, vision_cfg.ball_hsv_hi, "vision.ball"),
            vision_cfg.min_area_px,
        )

    def _circle(self, h: int, w: int, circle: tuple[float, float, float]) -> np.ndarray:
        k = (h, w, *circle)
        m = self._masks.get(k)
        if m is None:
            m = np.zeros((h, w), np.uint8)
            cv2.circle(m, (round(circle[0]), round(circle[1])), round(circle[2]), 255, -1)
            self._masks[k] = m
        return m

    def find(
        self, image: np.ndarray, *, circle: tuple[float, float, float] | None = None
    ) -> tuple[BlobResult, BlobResult]:
        """(goal, ball) in an H x W x 3 uint8 RGB image. ``circle`` = (cx, cy, r) px
        keeps only that disc (an omni mirror's image in a real donut picture)."""
        hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
        h, w = image.shape[:2]
        roi = self._circle(h, w, circle) if circle else None
        return self._blob(hsv, self.goal, roi, w, h), self._blob(hsv, self.ball, roi, w, h)

    def _blob(
        self, hsv: np.ndarray, rng: ColourRange, roi: np.ndarray | None, w: int, h: int
    ) -> BlobResult:
        mask = cv2.inRange(hsv, rng.lo, rng.hi)
        if roi is not None:
            mask = cv2.bitwise_and(mask, roi)
        m = cv2.moments(mask, binaryImage=True)
        area = m["m00"]
        if area < self.min_area_px:
            return BlobResult(False, 0.0, 0.0, float(area))
        # moments use integer pixel coordinates; +0.5 moves them to pixel centres.
        return BlobResult(
            True, (m["m10"] / area + 0.5) / w, (m["m01"] / area + 0.5) / h, float(area)
        )
