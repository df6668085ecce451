"""The field the robot drives on, as the evaluation, the demo report and ``strata log
plot`` use it: its size and the goal's mouth, read from the run's world config
(``sim.world`` merged over ``sim_backend/world.toml``) without starting the simulator,
and the one drawer of it.

Field frame: x along the field towards the goal, y to the left, origin at the field's
centre; metres.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from controller.config import StrataConfig
from hal.errors import ConfigError

if TYPE_CHECKING:
    from sim_backend.config import WorldConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FieldGeometry:
    """The field's inner wall faces and the goal mouth, metres, field frame."""

    length_m: float
    width_m: float
    goal_width_m: float
    goal_xy: tuple[float, float] = (0.0, 0.0)  # the centre of the goal's face on the floor

    @property
    def half(self) -> tuple[float, float]:
        return self.length_m / 2, self.width_m / 2

    @property
    def size(self) -> tuple[float, float]:
        """(length, width), m."""
        return self.length_m, self.width_m

    @classmethod
    def from_world(cls, w: WorldConfig) -> FieldGeometry:
        """From the world's config (:func:`sim_backend.config.load_world`). The goal is
        a panel against the +x wall centred on y = 0, its face ``goal.depth_m`` in front
        of the wall: where ``SimWorld.ground_truth`` puts it (the same expression)."""
        f, g = w.field, w.goal
        return cls(f.length_m, f.width_m, g.width_m, (f.length_m / 2 - g.depth_m, 0.0))


def load_field(cfg: StrataConfig) -> FieldGeometry:
    """The field of the run's world (the config's ``sim.world`` over the default world
    file, as the sim backend loads it). ConfigError if that world file is not usable."""
    from sim_backend.config import load_world  # PyBullet-free: the config only

    return FieldGeometry.from_world(load_world(cfg.sim.world or None))


def field_geometry(cfg: StrataConfig | Mapping[str, Any]) -> FieldGeometry | None:
    """:func:`load_field`, or None if it cannot be had (no sim backend installed, the
    world file gone or broken): for pictures, which then go without the field. ``cfg``
    may be the plain dict a log recorded (a log of another version must still plot)."""
    try:
        if isinstance(cfg, StrataConfig):
            return load_field(cfg)
        from sim_backend.config import load_world

        world_path = (cfg.get("sim") or {}).get("world", "") or None
        return FieldGeometry.from_world(load_world(world_path))
    except ImportError:
        log.info("sim_backend not importable; drawing without the field")
    except (ConfigError, OSError, KeyError, TypeError, ValueError) as e:
        # a world file that moved or broke must not stop the pictures
        log.warning("world config not usable (%s); drawing without the field", e)
    return None


def draw_field(ax: Any, geo: FieldGeometry, *, goal_lw: float = 6.0, labels: bool = True) -> None:
    """The walls and the goal's mouth on a matplotlib ``ax`` (equal aspect, the field
    and 0.2 m around it in view); labelled "field walls" and "goal" for a legend."""
    hx, hy = geo.half
    ax.plot(
        [-hx, hx, hx, -hx, -hx],
        [-hy, -hy, hy, hy, -hy],
        color="0.3",
        lw=1.5,
        label="field walls" if labels else None,
    )
    # the mouth on the +x wall it stands against (its face is goal.depth_m inside)
    gy = geo.goal_xy[1]
    g = geo.goal_width_m / 2
    ax.plot(
        [hx, hx],
        [gy - g, gy + g],
        color="#f2c200",
        lw=goal_lw,
        solid_capstyle="butt",
        label="goal" if labels else None,
    )
    ax.set_aspect("equal")
    ax.set_xlim(-hx - 0.2, hx + 0.2)
    ax.set_ylim(-hy - 0.2, hy + 0.2)
