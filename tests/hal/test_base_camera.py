"""hal.camera through a fake backend: what the Camera base class owns (connection
state, sequence numbers, the check of what a backend returns) and the two models."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from hal.camera import (
    Camera,
    Frame,
    OmniMirrorModel,
    PinholeModel,
    camera_model_from_dict,
)
from hal.errors import CameraError, ConfigError, NotConnectedError
from tests.fakes import FakeCamera, small_model


def test_read_needs_connect_and_connect_and_close_run_their_hooks_once() -> None:
    cam = FakeCamera("front")
    assert not cam.is_connected
    with pytest.raises(NotConnectedError, match="front"):
        cam.read()
    cam.connect()
    cam.connect()
    assert cam.is_connected and cam.calls == ["connect"]
    cam.close()
    cam.close()
    assert not cam.is_connected and cam.calls == ["connect", "close"]
    with pytest.raises(NotConnectedError):
        cam.read()


def test_frames_carry_name_model_stamp_and_count_from_zero() -> None:
    images = [np.full((6, 8, 3), v, np.uint8) for v in (10, 20)]
    with FakeCamera("wide", images=images) as cam:
        frames = [cam.read() for _ in range(3)]
    assert [f.seq for f in frames] == [0, 1, 2]
    assert [f.stamp_ns for f in frames] == [1000, 2000, 3000]
    assert [int(f.image[0, 0, 0]) for f in frames] == [10, 20, 20]
    assert all(isinstance(f, Frame) and f.camera == "wide" for f in frames)
    assert all(f.model is cam.model for f in frames)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((6, 8, 3), np.float32),  # not uint8
        np.zeros((6, 8), np.uint8),  # not RGB
        np.zeros((8, 6, 3), np.uint8),  # transposed
    ],
)
def test_a_backend_image_of_the_wrong_shape_or_type_is_refused_and_not_counted(
    bad: np.ndarray,
) -> None:
    good = np.zeros((6, 8, 3), np.uint8)
    with FakeCamera("c", make=lambda n: bad if n == 0 else good) as cam:
        with pytest.raises(CameraError, match=r"expected \(6, 8, 3\) uint8"):
            cam.read()
        assert cam.read().seq == 0  # the refused image used no sequence number


def test_a_device_error_passes_through_and_the_camera_recovers() -> None:
    with FakeCamera("c", fail_reads=1) as cam:
        with pytest.raises(CameraError, match="no frame"):
            cam.read()
        assert cam.read().seq == 0


def test_a_failed_connect_leaves_the_camera_closed() -> None:
    cam = FakeCamera("c", fail_connect=True)
    with pytest.raises(CameraError):
        cam.connect()
    assert not cam.is_connected
    cam.close()  # nothing to close
    assert cam.calls == ["connect"]


def test_reads_from_several_threads_get_distinct_sequence_numbers() -> None:
    seqs: list[int] = []
    lock = threading.Lock()
    with FakeCamera("c") as cam:

        def reader() -> None:
            for _ in range(50):
                s = cam.read().seq
                with lock:
                    seqs.append(s)

        threads = [threading.Thread(target=reader) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert sorted(seqs) == list(range(200))


def test_camera_is_abstract() -> None:
    with pytest.raises(TypeError):
        Camera("x", small_model())  # type: ignore[abstract]


def test_pinhole_from_fov_and_projection() -> None:
    m = PinholeModel.from_fov(640, 480, 90.0, 60.0, tilt_deg=10.0)
    assert m.fx == pytest.approx(320.0) and m.cx == 320.0 and m.cy == 240.0
    assert m.fy == pytest.approx(240.0 / math.tan(math.radians(30.0)))
    uv = m.project(np.array([[0.0, 0.0, 2.0], [1.0, 0.5, 1.0], [0.0, 0.0, -1.0]]))
    assert uv[0] == pytest.approx([320.0, 240.0])
    assert uv[1] == pytest.approx([320.0 + m.fx, 240.0 + 0.5 * m.fy])
    assert np.isnan(uv[2]).all()  # behind the camera
    with pytest.raises(ConfigError, match="size"):
        PinholeModel.from_fov(0, 480, 90.0, 60.0)
    with pytest.raises(ConfigError, match="field of view"):
        PinholeModel.from_fov(640, 480, 180.0, 60.0)


def _omni() -> OmniMirrorModel:
    return OmniMirrorModel(400, 400, 200.0, 200.0, 180.0, 300.0, 0.3, 0.8)


def test_omni_radius_and_distance_are_inverse_and_saturate_at_the_horizon() -> None:
    m = _omni()
    rho = np.array([0.0, 0.2, 1.0, 5.0])
    assert m.distance_of_radius(m.radius_of_distance(rho)) == pytest.approx(rho, abs=1e-9)
    assert float(m.radius_of_distance(1e9)) == pytest.approx(m.f_px / m.xi, rel=1e-6)
    assert np.isnan(m.distance_of_radius(m.f_px / m.xi + 1.0))


def test_omni_bearing_convention_ahead_is_up_left_is_left() -> None:
    m = _omni()
    ahead = m.pixel_of(1.0, 0.0)
    left = m.pixel_of(1.0, math.pi / 2)
    assert ahead[0] == pytest.approx(m.cx) and ahead[1] < m.cy
    assert left[0] < m.cx and left[1] == pytest.approx(m.cy)
    for b in (-2.0, -0.5, 0.0, 0.7, 3.0):
        u, v = m.pixel_of(0.8, b)
        assert float(m.bearing_of_pixel(u, v)) == pytest.approx(b)


def test_omni_model_rejects_impossible_mirrors() -> None:
    with pytest.raises(ConfigError, match="xi"):
        OmniMirrorModel(400, 400, 200.0, 200.0, 180.0, 300.0, 0.3, 1.0)
    with pytest.raises(ConfigError, match="positive"):
        OmniMirrorModel(400, 400, 200.0, 200.0, 180.0, 300.0, 0.0, 0.8)


def test_models_round_trip_through_dicts_and_bad_dicts_are_config_errors() -> None:
    for m in (PinholeModel.from_fov(64, 48, 70.0, 50.0), _omni()):
        assert camera_model_from_dict(m.to_dict()) == m
    with pytest.raises(ConfigError, match="unknown camera model kind"):
        camera_model_from_dict({"kind": "fisheye"})
    with pytest.raises(ConfigError, match="bad pinhole"):
        camera_model_from_dict({"kind": "pinhole", "width": 4})
