"""The omni camera against the hyperbolic-mirror model it carries (ALGORITHM.md 7):
bearings preserved, radius growing with distance, goal blob where the model puts it."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from controller.config import load_config
from sim_backend.world import SimWorld
from tests.sim_backend.helpers import wrap

VISION = load_config().vision


def _goal_bearing(g: dict) -> float:
    r = g["robot"]
    return wrap(math.atan2(g["goal"]["y"] - r["y"], g["goal"]["x"] - r["x"]) - r["yaw"])


def _centroid_bearing(world: SimWorld, blob: dict) -> float:
    m = world.camera_models()["omni"]
    return float(m.bearing_of_pixel(blob["u"] * m.width, blob["v"] * m.height))


@pytest.mark.parametrize(
    "pose",
    [
        (0.0, 0.0, 0.0),
        (-2.0, 0.0, 2.5),
        (1.0, 0.0, -1.2),
        (-3.0, -2.0, 0.5),
        (-3.5, 2.5, 3.0),
        (-1.0, 1.5, -2.0),
        (0.0, -2.0, 1.0),
    ],
)
def test_goal_centroid_bearing_equals_true_bearing(world: SimWorld, pose) -> None:
    """Within 0.5 deg on the field's axis (a symmetric view) and 1.5 deg elsewhere at
    4 m or more from the goal: the 2 m goal seen obliquely has its near half larger
    in the image, which pulls the centroid a little towards the near post."""
    world.place_robot(*pose)
    world.place_ball(-4.0, 2.7)
    g = world.ground_truth(vision=True)
    blob = g["vision"]["omni"]
    assert blob["visible"] and blob["area_px"] > 20
    err = math.degrees(wrap(_centroid_bearing(world, blob) - _goal_bearing(g)))
    assert abs(err) <= (0.5 if pose[1] == 0.0 else 1.5), err


def _model_goal_mask(world: SimWorld) -> np.ndarray:
    """The goal face drawn by the mirror model alone: each pixel centre's ray, from
    OmniMirrorModel's inverse, hits the goal's face or not. No renderer, no LUT."""
    m = world.camera_models()["omni"]
    c = world.goal_front_corners()
    eye, axes = world.camera_pose("omni")  # rows: robot x, y, z in the world
    jj, ii = np.meshgrid(np.arange(m.width) + 0.5, np.arange(m.height) + 0.5)
    r = np.hypot(jj - m.cx, ii - m.cy)
    rho = m.distance_of_radius(r)  # the floor point this pixel sees
    b = m.bearing_of_pixel(jj, ii)
    ray = (
        np.stack([rho * np.cos(b), rho * np.sin(b), np.full(r.shape, -m.mirror_height_m)], axis=-1)
        @ axes
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (c[0, 0] - eye[0]) / ray[..., 0]
        hit = eye + t[..., None] * ray
        mask = (
            (t > 0)
            & (np.abs(hit[..., 1]) <= c[0, 1])
            & (hit[..., 2] >= 0)
            & (hit[..., 2] <= c[2, 2])
        )
    r_min = m.radius_of_distance(world.cfg.cameras.omni.min_distance_m)
    return mask & np.isfinite(rho) & (r <= m.radius_px) & (r >= r_min)


@pytest.mark.parametrize(
    "pose",
    [(0.0, 0.0, 0.0), (2.0, 1.0, 2.0), (3.0, -1.5, -0.7), (-3.0, -2.0, 0.5), (3.5, 2.0, 1.0)],
)
def test_goal_truth_matches_mirror_model(world: SimWorld, pose) -> None:
    """Centroid within 1 px of the model's own drawing of the goal, area within 0.6 px
    per boundary pixel (near the horizon the views sample ~1 px of output per 2-3 px
    radially, so the blob's edge may move by about a pixel either way)."""
    world.place_robot(*pose)
    world.place_ball(-4.0, 2.7)
    blob = world.ground_truth(vision=True)["vision"]["omni"]
    mask = _model_goal_mask(world)
    m = world.camera_models()["omni"]
    ii, jj = np.nonzero(mask)
    assert blob["visible"]
    assert blob["u"] * m.width == pytest.approx(jj.mean() + 0.5, abs=1.0)
    assert blob["v"] * m.height == pytest.approx(ii.mean() + 0.5, abs=1.0)
    contours = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0]
    perimeter = sum(cv2.arcLength(cnt, True) for cnt in contours)
    assert abs(blob["area_px"] - ii.size) <= 0.6 * perimeter


def test_goal_foot_radius_grows_with_distance_as_the_model_says(world: SimWorld) -> None:
    """Facing the goal from further and further: the innermost goal pixel (its foot)
    sits at radius_of_distance(d), and the radius grows with d."""
    m = world.camera_models()["omni"]
    world.place_ball(-4.0, 2.7)
    radii, expected = [], []
    for d in (0.8, 1.5, 2.5, 4.0, 6.0, 8.0):
        gx = world.ground_truth()["goal"]["x"]
        world.place_robot(gx - d, 0.0, 0.7)  # any heading: the mirror sees all round
        img = world.render("omni")
        ii, jj = np.nonzero(
            cv2.inRange(
                cv2.cvtColor(img, cv2.COLOR_RGB2HSV),
                np.array(VISION.goal_hsv_lo, np.uint8),
                np.array(VISION.goal_hsv_hi, np.uint8),
            )
        )
        r = np.hypot(jj + 0.5 - m.cx, ii + 0.5 - m.cy)
        radii.append(float(r.min()))
        expected.append(float(m.radius_of_distance(d)))
    assert all(b > a for a, b in zip(radii, radii[1:], strict=False)), radii
    assert radii == pytest.approx(expected, abs=1.5)
    assert max(radii) < m.radius_px  # saturating inside the horizon circle


@pytest.mark.parametrize("bearing_deg", [0, 30, 75, 120, 170, -45, -100, -160])
def test_ball_seen_at_its_true_bearing(world: SimWorld, bearing_deg: float) -> None:
    world.place_robot(-1.0, 0.0, 0.4)
    b = math.radians(bearing_deg) + 0.4
    world.place_ball(-1.0 + 1.5 * math.cos(b), 1.5 * math.sin(b))
    img = world.render("omni")
    ii, jj = np.nonzero(
        cv2.inRange(
            cv2.cvtColor(img, cv2.COLOR_RGB2HSV),
            np.array(VISION.ball_hsv_lo, np.uint8),
            np.array(VISION.ball_hsv_hi, np.uint8),
        )
    )
    assert ii.size > 5
    m = world.camera_models()["omni"]
    seen = float(m.bearing_of_pixel(jj.mean() + 0.5, ii.mean() + 0.5))
    assert math.degrees(abs(wrap(seen - math.radians(bearing_deg)))) < 1.0
    truth = world.ground_truth(vision=True)["vision_ball"]["omni"]
    assert truth["area_px"] == ii.size  # nearest remap: the image is its segmentation
    assert truth["u"] * m.width == pytest.approx(jj.mean() + 0.5)
    assert truth["v"] * m.height == pytest.approx(ii.mean() + 0.5)
