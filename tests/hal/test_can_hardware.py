"""CanHardware from the merged config: the emulated ODrive on the virtual bus."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from controller.config import StrataConfig, load_config
from hal.can import protocol as p
from hal.can.hardware import CanHardware
from hal.drive import DriveHealth
from hal.errors import ConfigError
from hal.registry import open_hardware

ROOT = Path(__file__).resolve().parents[2]


def _config(channel: str, **can_over) -> StrataConfig:
    cfg = load_config()
    cfg.can.update(
        {
            "interface": "virtual",
            "channel": channel,
            "emulate": True,
            "emulate_plant": "motor",
            "heartbeat_period_s": 0.05,
            **can_over,
        }
    )
    return cfg


def test_registry_opens_can_hardware_and_it_drives_the_emulated_odrive(channel):
    hw = open_hardware("can", _config(channel), seed=3)
    assert isinstance(hw, CanHardware) and not hw.lockstep and hw.cameras == {}
    with hw:
        for _ in range(10):
            hw.drive.apply(0.2, 0.2)
            hw.advance()
        st = hw.drive.state()
        assert st.health is DriveHealth.READY and st.engaged
        assert st.left.velocity_rad_s > 1.0 and st.right.velocity_rad_s > 1.0
        assert hw.emulator.axis(1).input_torque == pytest.approx(-0.2)  # direction -1
        assert hw.tick == 10 and hw.ground_truth() is None
    assert hw.emulator.axis(0).state == p.AxisState.IDLE


def test_advance_keeps_the_control_period(channel):
    cfg = _config(channel)
    cfg.hal.period_s = 0.02
    with CanHardware(cfg, seed=0) as hw:
        t0 = time.monotonic()
        for _ in range(10):
            hw.drive.apply(0.0, 0.0)
            hw.advance()
        assert 0.17 < time.monotonic() - t0 < 0.4


def test_emulation_on_a_real_interface_is_refused(channel):
    with pytest.raises(ConfigError, match="virtual"):
        CanHardware(_config(channel, interface="socketcan"), seed=0)


def test_unknown_can_keys_and_bad_plant_are_config_errors(channel):
    with pytest.raises(ConfigError, match="unknown"):
        CanHardware(_config(channel, node_idz=[0, 1]), seed=0)
    with pytest.raises(ConfigError, match="emulate_plant"):
        CanHardware(_config(channel, emulate_plant="water"), seed=0)


SCRIPT = textwrap.dedent("""
    import sys, time
    from controller.config import load_config
    from hal.can.hardware import CanHardware
    cfg = load_config()
    cfg.can.update(interface="virtual", channel=sys.argv[1], emulate=True,
                      emulate_plant="motor", heartbeat_period_s=0.05)
    hw = CanHardware(cfg, seed=0)
    emu = hw.emulator
    try:
        with hw:
            print("ready", flush=True)
            while True:
                hw.drive.apply(0.3, 0.3)
                hw.advance()
    finally:
        # The emulator saw the shutdown; print the last commands it received.
        for _, node, name, value in emu.commands()[-6:]:
            print("cmd", node, name, value, flush=True)
""")


def test_sigterm_stops_with_zero_torque_then_idle(channel, tmp_path):
    script = tmp_path / "peer.py"
    script.write_text(SCRIPT)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, str(script), channel],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 128 + signal.SIGTERM, err
    cmds = [line.split()[1:] for line in out.splitlines() if line.startswith("cmd")]
    names = [(c[0], c[1], float(c[2])) for c in cmds]
    zero_at = max(i for i, c in enumerate(names) if c[1] == "Set_Input_Torque" and c[2] == 0.0)
    idle = [i for i, c in enumerate(names) if c[1] == "Set_Axis_State" and c[2] == 1]
    assert len(idle) == 2 and zero_at < min(idle), names


def _coupled_run(channel: str, seed: int) -> tuple[list, list, int]:
    cfg = load_config()
    cfg.can.update(interface="virtual", channel=channel, emulate=True)
    hw = CanHardware(cfg, seed=seed)
    poses, wheels = [], []
    with hw:
        for k in range(30):
            hw.drive.apply(0.3 if k < 20 else -0.2, 0.1 if k < 10 else 0.4)
            hw.advance()
            st = hw.drive.state()
            wheels.append((st.left.angle_rad, st.right.velocity_rad_s))
            poses.append(hw.ground_truth()["robot"])
    return poses, wheels, hw.sync_misses


def test_the_coupled_can_path_repeats_with_the_same_seed(channel):
    pytest.importorskip("pybullet")
    a = _coupled_run(channel + "-a", seed=5)
    b = _coupled_run(channel + "-b", seed=5)
    assert a[2] == 0 and b[2] == 0  # every tick's frames crossed in time
    assert a[0] == b[0] and a[1] == b[1]
    assert a[0][-1] != a[0][0]  # and the robot did move


def test_coupled_to_the_simulator_the_can_path_drives_the_pybullet_robot(channel):
    pytest.importorskip("pybullet")
    cfg = load_config()
    cfg.can.update(interface="virtual", channel=channel, emulate=True)  # plant "sim"
    hw = CanHardware(cfg, seed=1)
    assert hw.lockstep and set(hw.cameras) == {"wide", "omni"}
    with hw:
        g0 = hw.ground_truth()["robot"]
        for _ in range(45):  # 1.5 s of sim time, forward on both wheels
            hw.drive.apply(0.3, 0.3)
            hw.advance()
        st = hw.drive.state()
        world_l, world_r = hw.world.wheel_states()
        g1 = hw.ground_truth()["robot"]
        assert hw.cameras["omni"].read().image.ndim == 3
    # after advance() the encoders the drive decoded are this step's simulated wheels
    # (through direction -1 on the right motor), to float32 precision
    assert st.left.velocity_rad_s > 5 and st.right.velocity_rad_s > 5
    assert st.left.velocity_rad_s == pytest.approx(world_l.velocity_rad_s, rel=1e-6)
    assert st.right.angle_rad == pytest.approx(world_r.angle_rad, rel=1e-6)
    assert hw.sync_misses == 0
    # and the robot went forward along its heading
    dx, dy = g1["x"] - g0["x"], g1["y"] - g0["y"]
    assert math.hypot(dx, dy) > 0.3
    assert dx * math.cos(g0["yaw"]) + dy * math.sin(g0["yaw"]) > 0.9 * math.hypot(dx, dy)
    assert hw.emulator.axis(0).state == p.AxisState.IDLE  # closed: zero torque, then idle
