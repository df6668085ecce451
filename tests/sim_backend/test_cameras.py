"""Both sim cameras: the Camera contract, colours against the vision HSV ranges,
and ground-truth goal blobs against the projection of the goal's known geometry."""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import pytest

from controller.config import load_config
from hal.camera import OmniMirrorModel, PinholeModel
from hal.errors import ConfigError, NotConnectedError
from sim_backend.camera import SimCamera, make_sim_cameras
from sim_backend.world import SimWorld, load_world

VISION = load_config().vision


def _hsv_mask(rgb: np.ndarray, lo: list[int], hi: list[int]) -> np.ndarray:
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    return cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8)) > 0


def test_camera_contract() -> None:
    w = SimWorld(load_world(None), 3)
    cams = make_sim_cameras(w)
    assert set(cams) == {"wide", "omni"}
    assert isinstance(cams["wide"].model, PinholeModel) and isinstance(
        cams["omni"].model, OmniMirrorModel
    )
    try:
        for name, cam in cams.items():
            assert isinstance(cam, SimCamera)
            with pytest.raises(NotConnectedError):
                cam.read()
            cam.connect()  # connects the shared world too
            assert cam.is_connected and w.is_connected
            t0 = time.time_ns()
            frames = [cam.read() for _ in range(3)]
            m = cam.model
            for i, f in enumerate(frames):
                assert f.image.shape == (m.height, m.width, 3) and f.image.dtype == np.uint8
                assert f.seq == i and f.camera == name and f.model is m
                assert t0 <= f.stamp_ns <= time.time_ns()
            assert frames[0].image.std() > 5  # a real picture, not a blank
            cam.close()
            with pytest.raises(NotConnectedError):
                cam.read()
        assert cams["wide"].model.width == w.cfg.cameras.wide.width
        assert cams["omni"].model.width == w.cfg.cameras.omni.size
    finally:
        w.close()
    with pytest.raises(ConfigError, match="no sim camera"):
        SimCamera("thermal", w)


def test_omni_outside_mirror_circle_is_black(world: SimWorld) -> None:
    world.place_robot(-1.0, 0.5, 0.3)
    img = world.render("omni")
    m = world.camera_models()["omni"]
    jj, ii = np.meshgrid(np.arange(m.width), np.arange(m.height))
    r = np.hypot(jj + 0.5 - m.cx, ii + 0.5 - m.cy)
    assert not img[r > m.radius_px + 1].any()
    seg = world.segmentation("omni")
    assert (seg[r > m.radius_px + 1] == -1).all()
    assert (seg == world.floor_id).mean() > 0.3 and (seg == world.robot_id).any()
    assert (img[(r < m.radius_px - 2) & (r > m.radius_px - 10)].sum(axis=-1) > 0).mean() > 0.99


POSES = [
    (0.0, 0.0, 0.0),
    (2.5, 0.0, 0.0),
    (3.0, 1.0, 0.3),
    (2.8, -0.8, -0.5),
    (-2.0, 1.5, 2.0),
    (1.0, -2.0, -1.0),
]


@pytest.mark.parametrize("pose", POSES)
def test_only_goal_in_goal_colours_only_ball_in_ball_colours(world: SimWorld, pose) -> None:
    """The goal's pixels (segmentation) are inside the goal HSV range and nothing
    else is; likewise for the ball, in the wide camera where pixels are unmixed."""
    world.place_robot(*pose)
    world.place_ball(pose[0] + 1.0 * math.cos(pose[2]), pose[1] + 1.0 * math.sin(pose[2]))
    rgb, seg = world.render("wide"), world.segmentation("wide")
    goal = _hsv_mask(rgb, VISION.goal_hsv_lo, VISION.goal_hsv_hi)
    ball = _hsv_mask(rgb, VISION.ball_hsv_lo, VISION.ball_hsv_hi)
    np.testing.assert_array_equal(goal, seg == world.goal_id)
    np.testing.assert_array_equal(ball, seg == world.ball_id)
    assert ball.any()
    # omni: the remap is nearest-neighbour, so the same holds pixel for pixel.
    omni, seg = world.render("omni"), world.segmentation("omni")
    goal_truth, ball_truth = seg == world.goal_id, seg == world.ball_id
    np.testing.assert_array_equal(
        _hsv_mask(omni, VISION.goal_hsv_lo, VISION.goal_hsv_hi), goal_truth
    )
    np.testing.assert_array_equal(
        _hsv_mask(omni, VISION.ball_hsv_lo, VISION.ball_hsv_hi), ball_truth
    )
    assert goal_truth.any() and ball_truth.any()


def _polygon_centroid_area(poly: np.ndarray) -> tuple[float, float, float]:
    m = cv2.moments(poly.astype(np.float32))
    return m["m10"] / m["m00"], m["m01"] / m["m00"], m["m00"]


@pytest.mark.parametrize(
    "pose", [(2.5, 0.0, 0.0), (3.0, 1.0, -0.6), (2.8, -0.8, 0.45), (2.0, 0.3, 0.15)]
)
def test_wide_goal_truth_matches_projected_corners(world: SimWorld, pose) -> None:
    """Centroid and area of the goal's visible part = those of its face's corners
    projected through the pinhole model and clipped to the image."""
    world.place_robot(*pose)
    world.place_ball(-4.0, -2.5)
    truth = world.ground_truth(vision=True)["vision"]["wide"]
    m = world.camera_models()["wide"]
    eye, axes = world.camera_pose("wide")
    quad = m.project((world.goal_front_corners() - eye) @ axes.T)
    assert np.isfinite(quad).all()
    rect = np.array([[0, 0], [m.width, 0], [m.width, m.height], [0, m.height]], np.float32)
    area, clipped = cv2.intersectConvexConvex(quad.astype(np.float32), rect)
    assert area > 20, "pose chosen so the goal is in view"
    u, v, a = _polygon_centroid_area(clipped.reshape(-1, 2))
    perimeter = cv2.arcLength(clipped.reshape(-1, 1, 2), True)
    assert truth["visible"]
    assert abs(truth["area_px"] - a) <= 0.2 * perimeter + 2  # edge pixels go either way
    assert truth["u"] * m.width == pytest.approx(u, abs=0.3)
    assert truth["v"] * m.height == pytest.approx(v, abs=0.3)


def test_wide_goal_truth_invisible_when_facing_away(world: SimWorld) -> None:
    world.place_robot(2.0, 0.0, math.pi)
    truth = world.ground_truth(vision=True)["vision"]["wide"]
    assert truth == {"visible": False, "u": None, "v": None, "area_px": 0}
