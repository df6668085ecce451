"""The OpenCV camera backend on a video file the test writes: the Camera contract
(the same checks a sim camera must pass), colour order, timestamps, end-of-file
reconnect and loop, a donut image's goal found at the bearing it was drawn."""

from __future__ import annotations

import math
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from controller.config import load_config
from hal.camera import Frame, OmniMirrorModel
from hal.errors import CameraError, ConfigError, NotConnectedError
from hal.opencv_camera import OpenCVCamera, model_from_config, parse_source

W, H = 160, 120
OMNI = {
    "model": "omni",
    "width": W,
    "height": H,
    "cx": 84.0,
    "cy": 58.0,
    "radius_px": 50.0,
    "f_px": 40.0,
    "mirror_height_m": 0.3,
    "xi": 0.8,
}
GOAL_BEARING = math.radians(40.0)  # to the robot's left
GOAL_RHO_M = 1.5


def _donut(model: OmniMirrorModel, k: int) -> np.ndarray:
    """A BGR donut: grey floor inside the mirror radius, black elsewhere, a yellow goal
    blob at GOAL_BEARING / GOAL_RHO_M, and a frame counter bar in the corner."""
    img = np.zeros((H, W, 3), np.uint8)
    cv2.circle(img, (round(model.cx), round(model.cy)), round(model.radius_px), (90, 90, 90), -1)
    cv2.circle(img, (round(model.cx), round(model.cy)), 8, (0, 0, 0), -1)  # the camera's own hole
    u, v = model.pixel_of(GOAL_RHO_M, GOAL_BEARING)
    cv2.circle(img, (round(float(u)), round(float(v))), 6, (0, 230, 230), -1)  # BGR yellow
    img[0:8, 0 : 8 + 4 * k] = (255, 255, 255)
    return img


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cam") / "donut.avi"
    model = model_from_config(OMNI)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (W, H))
    assert writer.isOpened()
    for k in range(6):
        writer.write(_donut(model, k))
    writer.release()
    return path


def _camera(video: Path, **kw) -> OpenCVCamera:
    return OpenCVCamera.from_config("omni", {**OMNI, "source": str(video), **kw})


# -- the Camera contract ------------------------------------------------------------------
def test_read_before_connect_and_after_close_raise(video):
    cam = _camera(video)
    with pytest.raises(NotConnectedError):
        cam.read()
    with cam:
        cam.read()
    assert not cam.is_connected
    with pytest.raises(NotConnectedError):
        cam.read()


def test_frames_have_the_models_shape_rising_seq_and_stamps(video):
    with _camera(video) as cam:
        before = time.time_ns()
        frames = [cam.read() for _ in range(4)]
        after = time.time_ns()
    for k, f in enumerate(frames):
        assert isinstance(f, Frame) and f.camera == "omni" and f.seq == k
        assert f.image.shape == (H, W, 3) and f.image.dtype == np.uint8
        assert f.model == cam.model
    stamps = [f.stamp_ns for f in frames]
    assert before <= stamps[0] and stamps == sorted(stamps) and stamps[-1] <= after


def test_camera_contract(video):
    """The checks tests/sim_backend/test_cameras.py makes of a sim camera."""
    cam = _camera(video)
    assert isinstance(cam.model, OmniMirrorModel)
    with pytest.raises(NotConnectedError):
        cam.read()
    cam.connect()
    assert cam.is_connected
    t0 = time.time_ns()
    frames = [cam.read() for _ in range(3)]
    m = cam.model
    for i, f in enumerate(frames):
        assert f.image.shape == (m.height, m.width, 3) and f.image.dtype == np.uint8
        assert f.seq == i and f.camera == "omni" and f.model is m
        assert t0 <= f.stamp_ns <= time.time_ns()
    assert frames[0].image.std() > 5  # a real picture, not a blank
    cam.close()
    with pytest.raises(NotConnectedError):
        cam.read()


def test_the_vision_hsv_range_finds_the_goal_in_the_donut(video):
    vision = load_config().vision
    with _camera(video) as cam:
        rgb = cam.read().image
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    mask = (
        cv2.inRange(
            hsv,
            np.array(vision.goal_hsv_lo, np.uint8),
            np.array(vision.goal_hsv_hi, np.uint8),
        )
        > 0
    )
    vs, us = np.nonzero(mask)
    assert len(us) >= vision.min_area_px
    assert float(cam.model.bearing_of_pixel(us.mean(), vs.mean())) == pytest.approx(
        GOAL_BEARING, abs=0.05
    )


def test_frames_are_rgb_and_the_goal_is_at_its_bearing(video):
    with _camera(video) as cam:
        f = cam.read()
    m = cam.model
    assert isinstance(m, OmniMirrorModel) and (m.cx, m.cy, m.radius_px) == (84.0, 58.0, 50.0)
    img = f.image.astype(int)
    yellow = (img[..., 0] > 150) & (img[..., 1] > 150) & (img[..., 2] < 100)  # R, G high; B low
    vs, us = np.nonzero(yellow)
    assert len(us) > 50
    assert float(m.bearing_of_pixel(us.mean(), vs.mean())) == pytest.approx(GOAL_BEARING, abs=0.05)
    r = math.hypot(us.mean() - m.cx, vs.mean() - m.cy)
    assert float(m.distance_of_radius(r)) == pytest.approx(GOAL_RHO_M, rel=0.1)


def test_end_of_file_reconnects_and_starts_again(video):
    with _camera(video) as cam:
        bars = [int((cam.read().image[2, :, 0] > 128).sum()) for _ in range(8)]
    # frame k has a bar 8 + 4k px wide: 6 frames, then the reopened file from frame 0
    assert bars[:6] == pytest.approx([8, 12, 16, 20, 24, 28], abs=2)
    assert bars[6] == pytest.approx(8, abs=2) and cam.reconnects == 1


def test_loop_rewinds_without_reconnecting(video):
    with _camera(video, loop=True) as cam:
        for _ in range(8):
            cam.read()
    assert cam.reconnects == 0


def test_a_source_that_disappears_gives_camera_error(video, tmp_path):
    copy = tmp_path / "gone.avi"
    copy.write_bytes(video.read_bytes())
    with _camera(copy, reconnect_timeout_s=0.2) as cam:
        for _ in range(6):
            cam.read()
        copy.unlink()  # the device drops for good
        with pytest.raises(CameraError, match="gives no frames"):
            cam.read()


def test_missing_source_and_wrong_size_are_clear_errors(video, tmp_path):
    with pytest.raises(CameraError, match="cannot open"):
        OpenCVCamera.from_config("x", {**OMNI, "source": str(tmp_path / "none.avi")}).connect()
    wrong = OpenCVCamera.from_config(
        "x", {**OMNI, "width": 320, "height": 240, "cx": 160, "cy": 120, "source": str(video)}
    )
    with wrong, pytest.raises(CameraError, match="160x120"):
        wrong.read()
    half = OpenCVCamera.from_config(
        "x",
        {
            **OMNI,
            "width": 80,
            "height": 60,
            "cx": 42,
            "cy": 29,
            "radius_px": 25,
            "source": str(video),
            "resize": True,
        },
    )
    with half:
        assert half.read().image.shape == (60, 80, 3)


def test_crop_then_resize_keeps_the_mirror_centred(video):
    # a 100 x 100 square around the mirror centre (84, 58), scaled to 50 x 50
    cfg = {
        **OMNI,
        "width": 50,
        "height": 50,
        "cx": 25.0,
        "cy": 25.0,
        "radius_px": 25.0,
        "f_px": 20.0,
        "source": str(video),
        "resize": True,
        "crop": [34, 8, 100, 100],
    }
    with OpenCVCamera.from_config("omni", cfg) as cam:
        img = cam.read().image.astype(int)
    grey = (abs(img[..., 0] - 90) < 25) & (abs(img[..., 1] - img[..., 2]) < 20)
    vs, us = np.nonzero(grey)
    assert us.mean() == pytest.approx(25, abs=1.5) and vs.mean() == pytest.approx(25, abs=1.5)
    with pytest.raises(ConfigError, match="crop"):
        OpenCVCamera.from_config("omni", {**cfg, "crop": [0, 0, -1, 5]})


def test_config_errors():
    assert parse_source("0") == 0 and parse_source("rtsp://cam/1") == "rtsp://cam/1"
    with pytest.raises(ConfigError):
        parse_source("")
    with pytest.raises(ConfigError, match="radius_px"):
        model_from_config({k: v for k, v in OMNI.items() if k != "radius_px"})
    with pytest.raises(ConfigError, match="source"):
        OpenCVCamera.from_config("x", OMNI)
    pin = model_from_config(
        {
            "model": "pinhole",
            "width": 64,
            "height": 48,
            "hfov_deg": 35,
            "vfov_deg": 30,
            "tilt_deg": 23.5,
        }
    )
    assert pin.tilt_deg == 23.5 and pin.cx == 32
