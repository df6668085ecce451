"""Load and validate the simulated world's configuration (``sim_backend/world.toml``).

A user's world file is merged over the defaults key by key; every value is checked
once here, so the world itself can trust its numbers.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

from hal.errors import ConfigError
from hal.tomlconfig import merge, read_toml

DEFAULT_WORLD_PATH = Path(__file__).with_name("world.toml")

# key -> kind; kinds: "pos" (> 0), "nonneg" (>= 0), "num" (any finite), "int+" (int > 0),
# "rgb" (3 numbers in [0, 1]), "vec3" / "vec2" (finite numbers), "unit" ([0, 1]),
# "xi" ((0, 1)), or a tuple of allowed strings.
_SCHEMA: dict[str, dict[str, Any]] = {
    "field": {
        "length_m": "pos",
        "width_m": "pos",
        "wall_height_m": "pos",
        "wall_thickness_m": "pos",
        "floor_rgb": "rgb",
        "wall_rgb": "rgb",
        "friction": "nonneg",
        "restitution": "unit",
    },
    "goal": {"width_m": "pos", "height_m": "pos", "depth_m": "pos", "rgb": "rgb"},
    "ball": {
        "radius_m": "pos",
        "mass_kg": "pos",
        "rgb": "rgb",
        "lateral_friction": "nonneg",
        "rolling_friction": "nonneg",
        "restitution": "unit",
    },
    "robot": {
        "mass_kg": "pos",
        "body_length_m": "pos",
        "body_width_m": "pos",
        "body_height_m": "pos",
        "ground_clearance_m": "nonneg",
        "rgb": "rgb",
        "wheel_radius_m": "pos",
        "wheel_width_m": "pos",
        "wheel_mass_kg": "pos",
        "track_m": "pos",
        "wheel_friction": "nonneg",
        "caster_radius_m": "pos",
        "caster_offset_m": "pos",
        "caster_mass_kg": "pos",
        "motor_max_torque_nm": "pos",
        "motor_free_speed_rad_s": "pos",
        "wheel_viscous_nm_s": "nonneg",
    },
    "physics": {"max_substep_s": "pos", "solver_iterations": "int+", "gravity_m_s2": "nonneg"},
    "start": {"mode": ("random", "fixed"), "robot": "vec3", "ball": "vec2", "margin_m": "nonneg"},
    "render": {
        "light_direction": "vec3",
        "ambient": "unit",
        "diffuse": "unit",
        "specular": "unit",
        "near_m": "pos",
        "far_m": "pos",
    },
    "cameras.wide": {
        "width": "int+",
        "height": "int+",
        "hfov_deg": "pos",
        "vfov_deg": "pos",
        "tilt_deg": "num",
        "forward_m": "num",
        "height_m": "pos",
    },
    "cameras.omni": {
        "size": "int+",
        "radius_px": "pos",
        "mirror_height_m": "pos",
        "xi": "xi",
        "min_distance_m": "pos",
        "views": "int+",
        "view_width": "int+",
        "view_height": "int+",
    },
}


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _check(path: str, kind: Any, v: Any) -> Any:
    def bad(expected: str) -> ConfigError:
        return ConfigError(f"world key {path!r} must be {expected}, got {v!r}")

    if isinstance(kind, tuple):
        if v not in kind:
            raise bad("one of " + ", ".join(repr(k) for k in kind))
        return v
    if kind in ("rgb", "vec3", "vec2"):
        n = 2 if kind == "vec2" else 3
        if not (isinstance(v, list) and len(v) == n and all(_is_num(x) for x in v)):
            raise bad(f"a list of {n} numbers")
        if kind == "rgb" and not all(0.0 <= x <= 1.0 for x in v):
            raise bad("an RGB list with each value in [0, 1]")
        return [float(x) for x in v]
    if kind == "int+":
        if not (isinstance(v, int) and not isinstance(v, bool) and v > 0):
            raise bad("a positive integer")
        return v
    if not _is_num(v):
        raise bad("a finite number")
    v = float(v)
    checks = {
        "pos": (v > 0, "a positive number"),
        "nonneg": (v >= 0, "a number >= 0"),
        "unit": (0 <= v <= 1, "a number in [0, 1]"),
        "xi": (0 < v < 1, "a number in (0, 1)"),
        "num": (True, ""),
    }
    ok, expected = checks[kind]
    if not ok:
        raise bad(expected)
    return v


def validate_world_config(cfg: dict[str, Any]) -> dict[str, Any]:
    """Check every key of a complete world dict; return a copy with numbers as floats.

    Raises :class:`ConfigError` naming the key, what was expected and what came.
    """
    out = copy.deepcopy(cfg)
    for section, keys in _SCHEMA.items():
        node: Any = out
        for part in section.split("."):
            if not isinstance(node, dict) or part not in node:
                raise ConfigError(f"world config has no [{section}] table")
            node = node[part]
        for key, kind in keys.items():
            if key not in node:
                raise ConfigError(f"world config [{section}] lacks {key!r}")
            node[key] = _check(f"{section}.{key}", kind, node[key])
    f, g, r, o = out["field"], out["goal"], out["robot"], out["cameras"]["omni"]
    if g["width_m"] >= f["width_m"]:
        raise ConfigError(
            f"goal.width_m ({g['width_m']}) must be less than field.width_m ({f['width_m']})"
        )
    if r["track_m"] <= r["wheel_width_m"] or r["track_m"] / 2 + r["wheel_width_m"] / 2 > 1.0:
        raise ConfigError(
            f"robot.track_m ({r['track_m']}) must exceed the wheel width and stay under 2 m"
        )
    if r["caster_radius_m"] > r["wheel_radius_m"] + r["ground_clearance_m"]:
        raise ConfigError(
            "robot.caster_radius_m must be at most wheel_radius_m + ground_clearance_m"
        )
    if o["radius_px"] > o["size"] / 2:
        raise ConfigError(
            f"cameras.omni.radius_px ({o['radius_px']}) must fit in size/2 ({o['size'] / 2})"
        )
    if o["views"] < 3:
        raise ConfigError(f"cameras.omni.views must be at least 3, got {o['views']}")
    if not out["render"]["near_m"] < out["render"]["far_m"]:
        raise ConfigError("render.near_m must be less than render.far_m")
    return out


def load_world_config(path: str | Path | None = None) -> dict[str, Any]:
    """The world dict: ``sim_backend/world.toml``, with ``path`` (if given and not
    empty) merged over it key by key, then validated."""
    cfg = read_toml(DEFAULT_WORLD_PATH, "world file")
    if path:
        cfg = merge(cfg, read_toml(path, "world file"), what="world")
    return validate_world_config(cfg)
