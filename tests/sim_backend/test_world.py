"""Physics of the sim world: lockstep determinism, torque drive, placement."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from hal.errors import ConfigError, InvalidCommandError, NotConnectedError
from sim_backend.world import SimWorld, load_world
from tests.sim_backend.helpers import wrap

PERIOD = 1 / 30


def _run(seed: int, commands: list[tuple[float, float]], ticks_each: int = 15) -> list[dict]:
    """Poses after each block of ticks of a fresh world driven by ``commands``."""
    with SimWorld(load_world(None), seed) as w:
        w.set_wheels_engaged(True)
        poses = [w.ground_truth()]
        for cmd in commands:
            w.set_wheel_torques(*cmd)
            for _ in range(ticks_each):
                w.step(PERIOD)
            poses.append(w.ground_truth())
        return poses


COMMANDS = [(0.6, 0.6), (0.6, -0.2), (-0.4, 0.5), (0.3, 0.3)]


def test_same_seed_same_commands_same_poses_bit_for_bit() -> None:
    a, b = _run(7, COMMANDS), _run(7, COMMANDS)
    assert a == b  # float equality: bit for bit
    moved = math.hypot(
        a[-1]["robot"]["x"] - a[0]["robot"]["x"], a[-1]["robot"]["y"] - a[0]["robot"]["y"]
    )
    assert moved > 0.3


def test_other_commands_or_seed_give_other_poses() -> None:
    a = _run(7, COMMANDS)
    other = _run(7, [*COMMANDS[:2], (0.5, -0.4), (0.3, 0.3)])
    assert a[:3] == other[:3]  # identical until the commands differ
    assert a[-1]["robot"] != other[-1]["robot"]
    assert _run(8, COMMANDS[:1])[0]["robot"] != a[0]["robot"]  # the seed draws the start


def test_reconnect_starts_over() -> None:
    w = SimWorld(load_world(None), 4)
    with w:
        first = w.ground_truth()
        w.set_wheels_engaged(True)
        w.set_wheel_torques(0.5, 0.2)
        for _ in range(10):
            w.step(PERIOD)
        assert w.ground_truth() != first
    with w:
        assert w.ground_truth() == first and not w.wheels_engaged


def test_forward_torque_moves_forward(world: SimWorld) -> None:
    for yaw in (0.0, 2.0, -2.5):
        world.place_robot(-1.0, 0.0, yaw)
        world.place_ball(3.0, 2.5)
        world.set_wheels_engaged(True)
        world.set_wheel_torques(0.5, 0.5)
        for _ in range(30):
            world.step(PERIOD)
        g = world.ground_truth()["robot"]
        dx, dy = g["x"] + 1.0, g["y"]
        ahead = dx * math.cos(yaw) + dy * math.sin(yaw)
        side = -dx * math.sin(yaw) + dy * math.cos(yaw)
        assert ahead > 0.3, ahead
        assert abs(side) < 0.02 and abs(wrap(g["yaw"] - yaw)) < 0.02
        left, right = world.wheel_states()
        assert left.velocity_rad_s > 5 and right.velocity_rad_s > 5
        assert left.torque_nm == right.torque_nm == 0.5


def test_opposite_torques_turn_in_place_the_right_way(world: SimWorld) -> None:
    for sign in (1.0, -1.0):
        world.place_robot(0.0, 0.0, 0.0)
        world.place_ball(3.0, 2.5)
        world.set_wheels_engaged(True)
        world.set_wheel_torques(-0.3 * sign, 0.3 * sign)  # right forward turns left (yaw up)
        yaw_prev, turned = 0.0, 0.0
        for _ in range(15):
            world.step(PERIOD)
            g = world.ground_truth()["robot"]
            turned += wrap(g["yaw"] - yaw_prev)
            yaw_prev = g["yaw"]
        assert sign * turned > 0.5, turned
        assert math.hypot(g["x"], g["y"]) < 0.05


def test_idle_wheels_make_no_torque(world: SimWorld) -> None:
    world.place_robot(0.0, 0.0, 0.0)
    world.set_wheel_torques(0.6, 0.6)
    world.set_wheels_engaged(False)
    for _ in range(15):
        world.step(PERIOD)
    g = world.ground_truth()["robot"]
    assert math.hypot(g["x"], g["y"]) < 1e-3
    assert world.wheel_states()[0].torque_nm == 0.0


def test_speed_saturates_below_the_motor_free_speed(world: SimWorld) -> None:
    world.place_robot(-3.5, 0.0, 0.0)
    world.set_wheels_engaged(True)
    world.set_wheel_torques(1.0, 1.0)
    for _ in range(60):
        world.step(PERIOD)
    w_free = world.cfg.robot.motor_free_speed_rad_s
    v = world.wheel_states()[0].velocity_rad_s
    assert 0.8 * w_free < v < w_free


def test_place_robot_and_ball(world: SimWorld) -> None:
    world.set_wheels_engaged(False)
    world.place_robot(1.5, -2.0, 1.0)
    world.place_ball(-2.0, 1.0)
    g = world.ground_truth()
    assert g["robot"] == pytest.approx({"x": 1.5, "y": -2.0, "yaw": 1.0}, abs=1e-9)
    assert g["ball"] == pytest.approx({"x": -2.0, "y": 1.0}, abs=1e-9)
    assert g["goal"] == {"x": 4.5 - world.cfg.goal.depth_m, "y": 0.0}
    for _ in range(10):  # placed at rest: nothing drifts
        world.step(PERIOD)
    g2 = world.ground_truth()
    assert g2["ball"] == pytest.approx(g["ball"], abs=1e-3)
    assert g2["robot"] == pytest.approx(g["robot"], abs=1e-3)


@pytest.mark.parametrize(
    "pose", [(4.4, 0.0, 0.0), (0.0, -3.0, 0.0), (float("nan"), 0.0, 0.0), (0.0, 0.0, float("inf"))]
)
def test_place_outside_the_field_is_refused(world: SimWorld, pose) -> None:
    with pytest.raises(ConfigError, match="outside the field|finite"):
        world.place_robot(*pose)


def test_random_starts_stay_inside_and_apart() -> None:
    for seed in range(5):
        with SimWorld(load_world(None), seed) as w:
            g = w.ground_truth()
            r, b = g["robot"], g["ball"]
            assert abs(r["x"]) < 4.5 - 0.5 and abs(r["y"]) < 3.0 - 0.5
            assert math.hypot(r["x"] - b["x"], r["y"] - b["y"]) > 0.5


def test_bad_torque_and_seed_types(world: SimWorld) -> None:
    with pytest.raises(InvalidCommandError):
        world.set_wheel_torques(float("nan"), 0.0)
    assert SimWorld(load_world(None), np.int64(3)).seed == 3
    for bad in (1.5, True, "1"):
        with pytest.raises(ConfigError):
            SimWorld(load_world(None), bad)


def test_concurrent_wheel_reads_while_stepping(world: SimWorld) -> None:
    """A hal peer reads the wheels from its receive thread while the main thread steps."""
    world.set_wheels_engaged(True)
    world.set_wheel_torques(0.2, -0.2)
    errors: list[BaseException] = []
    stop = threading.Event()

    def reader() -> None:
        try:
            while not stop.is_set():
                world.wheel_states()
                world.ground_truth()
        except BaseException as exc:  # reported below
            errors.append(exc)

    t = threading.Thread(target=reader)
    t.start()
    try:
        for _ in range(60):
            world.step(PERIOD)
            world.render("omni")
    finally:
        stop.set()
        t.join()
    assert not errors
    world.set_wheels_engaged(False)


def test_use_before_connect_and_bad_period() -> None:
    w = SimWorld(load_world(None), 0)
    with pytest.raises(NotConnectedError):
        w.step(PERIOD)
    with pytest.raises(NotConnectedError):
        w.render("wide")
    with pytest.raises(ConfigError):
        SimWorld(load_world(None), -1)
    with w:
        with pytest.raises(ConfigError):
            w.step(0.0)
        with pytest.raises(ConfigError):
            w.render("thermal")
        assert np.isfinite(w.ground_truth()["robot"]["x"])
