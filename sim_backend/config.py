"""The simulated world's configuration (``sim_backend/world.toml``) as dataclasses, and
the run config's ``[sim]`` table.

A user's world file is merged over the defaults key by key; every value is checked
once here by the one coercer (:mod:`hal.coerce`), so the world itself can trust its
numbers. ``world.toml`` is the only place the world's values are written: these fields
have no defaults. Lengths m, masses kg, angles degrees, colours RGB in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from hal.coerce import Section, deep_merge, setting
from hal.config import RunConfig
from hal.errors import ConfigError
from hal.tomlconfig import read_toml

DEFAULT_WORLD_PATH = Path(__file__).with_name("world.toml")

RGB = tuple[float, float, float]
Vec3 = tuple[float, float, float]
Vec2 = tuple[float, float]


def _rgb() -> Any:
    return setting(ge=0.0, le=1.0)


@dataclass
class SimConfig(Section):
    """The run config's ``[sim]`` table. world: a world TOML merged over
    ``sim_backend/world.toml``; empty: that file alone."""

    WHERE = "sim"

    world: str = ""


class SimRunConfig(RunConfig, Protocol):
    """What the simulator backends read of the run config: ``[hal]`` and ``[sim]``."""

    @property
    def sim(self) -> SimConfig: ...


@dataclass
class FieldConfig(Section):
    length_m: float = setting(gt=0)  # along x, between the walls' inner faces
    width_m: float = setting(gt=0)  # along y
    wall_height_m: float = setting(gt=0)
    wall_thickness_m: float = setting(gt=0)
    floor_rgb: RGB = _rgb()
    wall_rgb: RGB = _rgb()
    friction: float = setting(ge=0)
    restitution: float = setting(ge=0, le=1)


@dataclass
class GoalConfig(Section):
    width_m: float = setting(gt=0)
    height_m: float = setting(gt=0)
    depth_m: float = setting(gt=0)
    rgb: RGB = _rgb()


@dataclass
class BallConfig(Section):
    radius_m: float = setting(gt=0)
    mass_kg: float = setting(gt=0)
    rgb: RGB = _rgb()
    lateral_friction: float = setting(ge=0)
    rolling_friction: float = setting(ge=0)
    restitution: float = setting(ge=0, le=1)


@dataclass
class RobotBodyConfig(Section):
    """The simulated robot (the learner never sees these numbers). Motor torque
    saturates at motor_max_torque_nm and falls linearly to zero at
    motor_free_speed_rad_s; wheel_viscous_nm_s: N m per rad/s."""

    mass_kg: float = setting(gt=0)
    body_length_m: float = setting(gt=0)
    body_width_m: float = setting(gt=0)
    body_height_m: float = setting(gt=0)
    ground_clearance_m: float = setting(ge=0)
    rgb: RGB = _rgb()
    wheel_radius_m: float = setting(gt=0)
    wheel_width_m: float = setting(gt=0)
    wheel_mass_kg: float = setting(gt=0)
    track_m: float = setting(gt=0)
    wheel_friction: float = setting(ge=0)
    caster_radius_m: float = setting(gt=0)
    caster_offset_m: float = setting(gt=0)
    caster_mass_kg: float = setting(gt=0)
    motor_max_torque_nm: float = setting(gt=0)
    motor_free_speed_rad_s: float = setting(gt=0)
    wheel_viscous_nm_s: float = setting(ge=0)

    def check(self, where: str) -> None:
        if self.track_m <= self.wheel_width_m or self.track_m / 2 + self.wheel_width_m / 2 > 1.0:
            raise ConfigError(
                f"{where}.track_m ({self.track_m}) must exceed the wheel width and stay under 2 m"
            )
        if self.caster_radius_m > self.wheel_radius_m + self.ground_clearance_m:
            raise ConfigError(
                f"{where}.caster_radius_m must be at most wheel_radius_m + ground_clearance_m"
            )


@dataclass
class PhysicsConfig(Section):
    max_substep_s: float = setting(gt=0)  # physics steps of at most this per control period
    solver_iterations: int = setting(gt=0)
    gravity_m_s2: float = setting(ge=0)


@dataclass
class StartConfig(Section):
    """ "random": poses drawn from the seed at connect(); "fixed": robot (x, y, yaw deg)
    and ball (x, y) as given."""

    mode: str = setting(choices=("random", "fixed"))
    robot: Vec3 = setting()
    ball: Vec2 = setting()
    margin_m: float = setting(ge=0)


@dataclass
class RenderConfig(Section):
    light_direction: Vec3 = setting()
    ambient: float = setting(ge=0, le=1)
    diffuse: float = setting(ge=0, le=1)
    specular: float = setting(ge=0, le=1)
    near_m: float = setting(gt=0)
    far_m: float = setting(gt=0)

    def check(self, where: str) -> None:
        if not self.near_m < self.far_m:
            raise ConfigError(f"{where}.near_m must be less than {where}.far_m")


@dataclass
class WideCameraConfig(Section):
    width: int = setting(gt=0)
    height: int = setting(gt=0)
    hfov_deg: float = setting(gt=0)
    vfov_deg: float = setting(gt=0)
    tilt_deg: float = setting()
    forward_m: float = setting()  # lens ahead of the axle
    height_m: float = setting(gt=0)  # lens above the floor


@dataclass
class OmniCameraConfig(Section):
    """Hyperbolic mirror (ALGORITHM.md 7), rendered from ``views`` pinhole views."""

    size: int = setting(gt=0)
    radius_px: float = setting(gt=0)
    mirror_height_m: float = setting(gt=0)
    xi: float = setting(gt=0, lt=1)
    min_distance_m: float = setting(gt=0)
    views: int = setting(ge=3)
    view_width: int = setting(gt=0)
    view_height: int = setting(gt=0)

    def check(self, where: str) -> None:
        if self.radius_px > self.size / 2:
            raise ConfigError(
                f"{where}.radius_px ({self.radius_px}) must fit in size/2 ({self.size / 2})"
            )


@dataclass
class CamerasConfig(Section):
    wide: WideCameraConfig = setting()
    omni: OmniCameraConfig = setting()


@dataclass
class WorldConfig(Section):
    """The whole world file."""

    field: FieldConfig = setting()
    goal: GoalConfig = setting()
    ball: BallConfig = setting()
    robot: RobotBodyConfig = setting()
    physics: PhysicsConfig = setting()
    start: StartConfig = setting()
    render: RenderConfig = setting()
    cameras: CamerasConfig = setting()

    def check(self, where: str) -> None:
        if self.goal.width_m >= self.field.width_m:
            raise ConfigError(
                f"goal.width_m ({self.goal.width_m}) must be less than field.width_m "
                f"({self.field.width_m})"
            )


def validate_world_config(cfg: dict[str, Any]) -> dict[str, Any]:
    """Check every key of a complete world dict; return a copy with numbers as floats.

    Raises :class:`ConfigError` naming the key, what was expected and what came.
    """
    return WorldConfig.from_dict(cfg).to_dict()


def load_world(path: str | Path | None = None) -> WorldConfig:
    """The world: ``sim_backend/world.toml``, with ``path`` (if given and not empty)
    merged over it key by key, checked."""
    cfg = read_toml(DEFAULT_WORLD_PATH, "world file")
    if path:
        cfg = deep_merge(cfg, read_toml(path, "world file"))
    return WorldConfig.from_dict(cfg)
