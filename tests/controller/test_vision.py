"""Segmentation on synthetic images with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from controller.config import load_config
from controller.vision.segment import ColourRange, Segmenter
from hal.errors import ConfigError

YELLOW = (230, 210, 20)
ORANGE = (255, 110, 0)


@pytest.fixture
def seg() -> Segmenter:
    return Segmenter.from_config(load_config().vision)


def test_rectangle_centroid_and_area(seg: Segmenter) -> None:
    img = np.zeros((60, 80, 3), np.uint8)
    img[10:20, 30:50] = YELLOW  # rows 10..19, cols 30..49: centre (40, 15)
    goal, ball = seg.find(img)
    assert goal.visible and goal.area_px == 200
    assert goal.u == pytest.approx(40 / 80) and goal.v == pytest.approx(15 / 60)
    assert not ball.visible


def test_ball_and_goal_apart(seg: Segmenter) -> None:
    img = np.zeros((60, 80, 3), np.uint8)
    img[0:4, 0:4] = ORANGE
    img[50:60, 70:80] = YELLOW
    goal, ball = seg.find(img)
    assert ball.visible and ball.u == pytest.approx(2 / 80) and ball.v == pytest.approx(2 / 60)
    assert goal.visible and goal.u == pytest.approx(75 / 80)


def test_nothing_visible_on_field_colours(seg: Segmenter) -> None:
    img = np.zeros((60, 80, 3), np.uint8)
    img[:] = (40, 140, 40)  # green carpet
    img[:10] = (240, 240, 240)  # white wall
    goal, ball = seg.find(img)
    assert not goal.visible and not ball.visible


def test_circle_mask_ignores_outside_of_mirror(seg: Segmenter) -> None:
    img = np.zeros((100, 100, 3), np.uint8)
    img[0:5, 0:5] = YELLOW  # corner: outside the disc
    goal, _ = seg.find(img, circle=(50, 50, 40))
    assert not goal.visible
    img[45:55, 45:55] = YELLOW
    goal, _ = seg.find(img, circle=(50, 50, 40))
    assert goal.visible and goal.area_px == 100


def test_bad_thresholds_are_a_config_error() -> None:
    with pytest.raises(ConfigError):
        ColourRange.from_lists([0, 0], [1, 1, 1], "x")
    with pytest.raises(ConfigError):
        ColourRange.from_lists([10, 0, 0], [5, 255, 255], "x")
