"""SimHardware and SimDrive: the HAL contract on the simulator, lockstep, timeout."""

from __future__ import annotations

import json
import math

import pytest

from controller.config import load_config
from hal.drive import DriveHealth
from hal.errors import ConfigError, DriveFaultError, InvalidCommandError, NotConnectedError
from hal.registry import open_hardware
from sim_backend.camera import SimCamera
from sim_backend.drive import SimDrive
from sim_backend.hardware import SimHardware


def _fixed_start_world(tmp_path, x: float = -2.0, yaw_deg: float = 0.0) -> str:
    f = tmp_path / "world.toml"
    f.write_text(f'[start]\nmode = "fixed"\nrobot = [{x}, 0.0, {yaw_deg}]\nball = [3.0, 2.5]\n')
    return str(f)


def _hardware(tmp_path, **drive) -> SimHardware:
    cfg = load_config(
        overrides={"sim": {"world": _fixed_start_world(tmp_path)}, "hal": {"drive": drive}}
    )
    return SimHardware(cfg, seed=1)


def test_bundle_shape_and_registry(tmp_path) -> None:
    hw = open_hardware("sim", load_config(), seed=0)
    assert isinstance(hw, SimHardware) and hw.lockstep
    assert set(hw.cameras) == {"wide", "omni"}
    assert all(isinstance(c, SimCamera) for c in hw.cameras.values())
    assert isinstance(hw.drive, SimDrive)
    assert hw.period_s == pytest.approx(1 / 30)
    with hw:
        assert hw.drive.health is DriveHealth.READY and not hw.world.wheels_engaged
        frames = {n: c.read() for n, c in hw.cameras.items()}
        assert frames["omni"].image.shape == (128, 128, 3)
        for _ in range(3):
            hw.advance()
        assert hw.tick == 3 and hw.world.sim_time_ns == 3 * round(1e9 * hw.period_s)
        hw.place_robot(1.0, -1.0, 0.5)
        hw.place_ball(2.0, 1.0)
        truth = hw.ground_truth(vision=True)
        assert truth["robot"] == pytest.approx({"x": 1.0, "y": -1.0, "yaw": 0.5})
        assert truth["ball"] == pytest.approx({"x": 2.0, "y": 1.0})
        json.dumps(truth)  # JSON-serialisable as promised
        assert set(truth) >= {"robot", "ball", "goal", "vision"}
    assert hw.drive.health is DriveHealth.STOPPED and not hw.world.is_connected
    with pytest.raises(NotConnectedError):
        hw.cameras["wide"].read()


def test_torque_through_the_drive_moves_the_robot(tmp_path) -> None:
    with _hardware(tmp_path) as hw:
        applied = hw.drive.apply(5.0, 5.0)  # clamped by the base class
        assert applied == (0.6, 0.6)
        x0 = hw.ground_truth()["robot"]["x"]
        for _ in range(10):
            hw.drive.apply(0.6, 0.6)
            hw.advance()
        st = hw.drive.state()
        assert st.engaged and st.left.torque_nm == 0.6 and st.left.velocity_rad_s > 2
        assert hw.ground_truth()["robot"]["x"] > x0 + 0.05
        with pytest.raises(InvalidCommandError):
            hw.drive.apply(float("nan"), 0.0)
        hw.drive.fault("test")
        assert hw.world.wheel_states()[0].torque_nm == 0.0 and not hw.world.wheels_engaged
        with pytest.raises(DriveFaultError):
            hw.drive.apply(0.1, 0.1)
        hw.drive.rearm()
        hw.drive.apply(0.1, 0.1)


@pytest.mark.parametrize("action", ["idle", "hold"])
def test_command_timeout_stops_the_wheels_in_sim_time(tmp_path, action: str) -> None:
    """No command for command_timeout_s (0.2 s = 6 ticks at 30 Hz) of simulated time:
    torque goes to zero; "idle" idles the motors, "hold" keeps them engaged."""
    with _hardware(tmp_path, timeout_action=action) as hw:
        for _ in range(15):
            hw.drive.apply(0.6, 0.6)
            hw.advance()
        driven = []
        for _ in range(12):
            hw.advance()
            driven.append(hw.world.wheel_states()[0].torque_nm)
        # Age after the k-th silent advance is k/30 s; the check runs before the step.
        assert driven[:6] == [0.6] * 6 and driven[7:] == [0.0] * 5
        assert hw.drive.stats["timeouts"] == 1
        assert hw.world.wheels_engaged is (action == "hold")
        assert hw.drive.health is DriveHealth.READY
        v_then = hw.world.wheel_states()[0].velocity_rad_s
        for _ in range(15):
            hw.advance()
        v_later = hw.world.wheel_states()[0].velocity_rad_s
        assert 0 <= v_later < v_then  # coasting down, no longer driven
        hw.drive.apply(0.3, 0.3)  # a new command re-engages
        assert hw.world.wheels_engaged


def test_same_seed_same_run_through_the_bundle(tmp_path) -> None:
    def run(seed: int) -> list[dict]:
        cfg = load_config()
        out = []
        with SimHardware(cfg, seed) as hw:
            for i in range(40):
                hw.drive.apply(0.5 * math.sin(i / 5), 0.5 * math.cos(i / 7))
                hw.advance()
                out.append(hw.ground_truth())
        return out

    assert run(11) == run(11)
    assert run(11)[-1] != run(12)[-1]


def test_bad_config_is_a_config_error(tmp_path) -> None:
    cfg = load_config()
    with pytest.raises(ConfigError, match="hal.period_s must be a number > 0, got -1"):
        cfg.hal.period_s = -1  # the typed config refuses it before any backend sees it
    cfg = load_config(overrides={"sim": {"world": str(tmp_path / "missing.toml")}})
    with pytest.raises(ConfigError, match="not found"):
        SimHardware(cfg, 0)
