"""The omni mirror's disc: one source (the camera's own table), and the robot's file
gives vision the circle it measured (issue 11, section 6: a ``[vision]`` key of its
own was never set by deploy/robot.toml, so the robot segmented the whole crop)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from controller import messages
from controller.bus import Node
from controller.config import load_config
from controller.run import PACKAGE_ROOT, mesh, spawn_peer, stop_peer
from controller.vision.circle import mirror_circles
from hal.errors import ConfigError

ROBOT_TOML = PACKAGE_ROOT / "deploy" / "robot.toml"
YELLOW = (255, 220, 0)  # inside the goal's HSV box


def test_the_robot_file_gives_vision_the_omni_cameras_circle() -> None:
    cfg = load_config(ROBOT_TOML)
    omni = cfg.can.cameras["omni"]
    assert mirror_circles(cfg) == {"omni": (omni["cx"], omni["cy"], omni["radius_px"])}
    assert mirror_circles(cfg) == {"omni": (64.0, 64.0, 62.0)}


def test_the_circle_follows_the_camera_table_and_its_defaults() -> None:
    cfg = load_config(ROBOT_TOML)
    del cfg.can.cameras["omni"]["cx"], cfg.can.cameras["omni"]["cy"]
    assert mirror_circles(cfg) == {"omni": (64.0, 64.0, 62.0)}  # the hal's default: the centre
    cfg.can.cameras["omni"]["radius_px"] = 50.0
    assert mirror_circles(cfg)["omni"][2] == 50.0
    cfg.can.cameras["omni"]["source"] = ""  # no omni camera: nothing to mask
    assert mirror_circles(cfg) == {}


def test_simulated_images_are_segmented_whole() -> None:
    assert mirror_circles(load_config()) == {}  # the render is black outside its mirror
    cfg = load_config(ROBOT_TOML)
    cfg.can.update(interface="virtual", emulate=True, emulate_plant="sim")
    assert mirror_circles(cfg) == {}  # the emulated ODrive's cameras are the simulator's


def test_a_vision_key_of_its_own_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "old.toml"
    f.write_text("[vision]\nomni_circle = [64, 64, 62]\n")
    with pytest.raises(ConfigError, match="omni_circle"):
        load_config(f)


def test_the_vision_peer_on_the_robot_ignores_the_goal_colour_outside_the_mirror(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Zenoh's flood cap (controller/bus.py flood_caps) would thin out the puts this
    # test makes back to back from one link; it tests the checks behind it.
    monkeypatch.setenv("STRATA_FLOOD_CAP_HZ", "0")
    cfg = load_config(ROBOT_TOML)
    buses = mesh(["vision", "cam"])
    run_config = tmp_path / "run-config.json"
    run_config.write_text(json.dumps(cfg.to_dict()))
    vision = spawn_peer("vision", run_config, buses["vision"], tmp_path / "vision.log")
    got: dict[int, Any] = {}
    lock = threading.Lock()

    def on_goal(m: Any, s: int, t: int) -> None:
        with lock:
            got[int(m.tick)] = m

    wide = np.zeros((48, 64, 3), np.uint8)
    corner = np.zeros((128, 128, 3), np.uint8)
    corner[0:8, 0:8] = YELLOW  # in the crop, outside the mirror's disc
    centre = corner.copy()
    centre[60:68, 60:68] = YELLOW
    try:
        with Node("cam", cfg.robot.id, buses["cam"]) as cam:
            cam.subscribe("vision/goal", on_goal)
            cam.announce()
            assert not cam.wait_for_peers(["vision"], 30.0), vision.tail()
            pubs = {c: cam.publisher(f"camera/{c}/image") for c in messages.CAMERAS}
            deadline = time.monotonic() + 10
            while not all(p.matched for p in pubs.values()) and time.monotonic() < deadline:
                time.sleep(0.01)
            for tick, omni in ((1, corner), (2, centre)):
                pubs["wide"].put(messages.image_message(wide, time.time_ns(), "wide"), seq=tick)
                pubs["omni"].put(messages.image_message(omni, time.time_ns(), "omni"), seq=tick)
            deadline = time.monotonic() + 10
            while len(got) < 2 and time.monotonic() < deadline:
                time.sleep(0.02)
    finally:
        code = stop_peer(vision)
    assert code == 0, vision.tail()
    assert sorted(got) == [1, 2], vision.tail()
    assert not got[1].goal_omni.visible  # the corner is housing, not goal
    assert got[2].goal_omni.visible and got[2].goal_omni.area_px == 64
    assert "(64.0, 64.0, 62.0)" in vision.log_path.read_text()
