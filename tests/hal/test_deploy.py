"""deploy/: the files a robot is set up with load, agree with each other, and the CAN
smoke test passes against the emulated ODrive."""

from __future__ import annotations

import configparser
import json
import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest
import zenoh

from controller.config import load_config
from hal.can.drive import CanDriveConfig
from hal.can.hardware import EXTRA_KEYS
from hal.opencv_camera import OpenCVCamera

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
PEERS = {"robot-hal", "robot-vision", "ws-explorer", "ws-recorder"}


def _zenoh(name: str) -> zenoh.Config:
    return zenoh.Config.from_file(str(DEPLOY / "zenoh" / f"{name}.json5"))


def test_zenoh_configs_load_and_form_a_full_mesh_without_multicast():
    hosts = {"robot": "strata-robot", "ws": "strata-ws"}
    listen = {}
    for name in PEERS:
        c = _zenoh(name)
        assert c.get_json("mode") == '"peer"'
        assert c.get_json("scouting/multicast/enabled") == "false"
        (ep,) = json.loads(c.get_json("listen/endpoints"))  # a JSON list of strings
        listen[name] = (hosts[name.split("-")[0]], ep.rsplit(":", 1)[1])
    for name in PEERS:
        connects = json.loads(_zenoh(name).get_json("connect/endpoints"))
        here = hosts[name.split("-")[0]]
        for other in PEERS - {name}:
            host, port = listen[other]
            want = f"tcp/127.0.0.1:{port}" if host == here else f"tcp/{host}:{port}"
            assert want in connects, f"{name} does not connect to {other} ({want})"


def test_systemd_units_run_known_peers_with_existing_files():
    units = sorted((DEPLOY / "systemd").glob("*.service"))
    assert {u.stem for u in units} == {
        "strata-can",
        "strata-hal",
        "strata-vision",
        "strata-explorer",
        "strata-recorder",
    }
    for u in units:
        cp = configparser.ConfigParser(strict=False, interpolation=None)
        cp.read(u)
        exec_start = cp["Service"]["ExecStart"]
        for path in re.findall(r"/opt/strata/deploy/(\S+?)(?=['\s]|$)", exec_start):
            assert (DEPLOY / path).exists(), f"{u.name} refers to missing deploy/{path}"
        m = re.search(r"strata node (\w+)", exec_start)
        if u.stem != "strata-can":
            assert m and m.group(1) == u.stem.removeprefix("strata-")
            assert cp["Service"]["KillSignal"] == "SIGTERM"
    hal = configparser.ConfigParser(strict=False, interpolation=None)
    hal.read(DEPLOY / "systemd" / "strata-hal.service")
    assert "strata-can.service" in hal["Unit"]["Requires"]


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_can_up_script_checks_its_arguments():
    script = str(DEPLOY / "can-up.sh")
    assert subprocess.run(["bash", "-n", script]).returncode == 0
    bad = subprocess.run(["bash", script, "can0", "300000"], capture_output=True, text=True)
    assert bad.returncode == 2 and "bitrate must be" in bad.stderr
    if shutil.which("ip"):
        gone = subprocess.run(
            ["bash", script, "nosuchcan7", "500000"], capture_output=True, text=True
        )
        assert gone.returncode == 1 and "no interface nosuchcan7" in gone.stderr


def test_robot_toml_builds_the_can_drive_and_cameras():
    cfg = tomllib.loads((DEPLOY / "robot.toml").read_text())
    cc = CanDriveConfig.from_dict(cfg["can"])
    assert (cc.interface, cc.channel, cc.node_ids) == ("socketcan", "can0", (0, 1))
    cams = {n: OpenCVCamera.from_config(n, d) for n, d in cfg["can"]["cameras"].items()}
    assert cams["omni"].model.kind == "omni" and cams["wide"].model.kind == "pinhole"
    assert set(cfg["can"]) <= EXTRA_KEYS | set(CanDriveConfig.__dataclass_fields__)
    # what the default config already knows merges cleanly (the camera keys await
    # their defaults in controller/strata.toml)
    known = {k: v for k, v in cfg["can"].items() if k in load_config().can.to_dict()}
    merged = load_config(overrides={"robot": cfg["robot"], "hal": cfg["hal"], "can": known})
    assert merged.hal.backend == "can" and merged.can.direction == (1, -1)


def test_smoke_test_passes_against_the_emulated_odrive(capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("can_smoke_test", DEPLOY / "can_smoke_test.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rc = mod.main(["--emulate", "--channel", "smoke-test", "--seconds", "0.3"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "both ODrives answer" in out and out.strip().endswith("PASS")
    assert re.search(r"left: turned \+\d", out) and re.search(r"right: turned \+\d", out)
