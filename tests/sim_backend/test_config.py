"""World configuration: defaults load, bad values give ConfigErrors naming the key."""

from __future__ import annotations

import pytest

from hal.errors import ConfigError
from sim_backend.config import WorldConfig, load_world, validate_world_config


def test_defaults_load_with_the_issues_field() -> None:
    cfg = load_world(None)
    assert (cfg.field.length_m, cfg.field.width_m) == (9.0, 6.0)
    wide = cfg.cameras.wide
    assert (wide.hfov_deg, wide.vfov_deg, wide.tilt_deg) == (35.0, 30.0, 23.5)
    assert load_world("") == cfg


def test_user_file_merges_over_defaults(tmp_path) -> None:
    f = tmp_path / "w.toml"
    f.write_text("[robot]\nmass_kg = 20\n[cameras.wide]\nwidth = 96\nheight = 72\n")
    cfg = load_world(f)
    assert cfg.robot.mass_kg == 20.0 and cfg.cameras.wide.width == 96
    assert cfg.robot.track_m == load_world(None).robot.track_m


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[field]\nlength_m = -9\n", "field.length_m"),
        ("[field]\nlengthm = 9\n", "lengthm"),
        ("[goal]\nrgb = [1, 2, 0]\n", "goal.rgb"),
        ("[goal]\nrgb = [1, 0]\n", "goal.rgb"),
        ("[cameras.omni]\nxi = 1.5\n", "cameras.omni.xi"),
        ("[cameras.omni]\nsize = 64\n", "radius_px"),
        ("[cameras.wide]\nwidth = 64.5\n", "cameras.wide.width"),
        ('[start]\nmode = "somewhere"\n', "start.mode"),
        ('[physics]\nmax_substep_s = "fast"\n', "physics.max_substep_s"),
        ("[goal]\nwidth_m = 7\n", "goal.width_m"),
        ("robot = 3\n", "robot"),
        ("[field\n", "not valid TOML"),
        ("[ball]\nmass_kg = true\n", "ball.mass_kg must be a number > 0, got True"),
        ("[render]\nnear_m = 20\n", "render.near_m must be less than render.far_m"),
        ("[cameras.omni]\nviews = 2\n", "cameras.omni.views must be an integer >= 3, got 2"),
        ("[cameras]\nwide = []\n", "cameras.wide must be a table, got []"),
    ],
)
def test_bad_values_name_the_key(tmp_path, text: str, words: str) -> None:
    f = tmp_path / "w.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=words.replace(".", r"\.").replace("[", r"\[")) as exc:
        load_world(f)
    assert "\n" not in str(exc.value)  # one line


def test_the_world_is_a_typed_tree_and_its_dict_round_trips(tmp_path) -> None:
    f = tmp_path / "w.toml"
    f.write_text('[start]\nmode = "fixed"\nrobot = [-3, 0, 90]\n')
    w = load_world(f)
    assert isinstance(w, WorldConfig) and w.start.mode == "fixed"
    assert w.start.robot == (-3.0, 0.0, 90.0) and isinstance(w.start.robot[0], float)
    assert w.cameras.omni.xi == 0.8 and w.physics.solver_iterations == 50
    d = w.to_dict()  # the plain content: lists and floats, as the file
    assert d["start"]["robot"] == [-3.0, 0.0, 90.0] and d == load_world(f).to_dict()
    assert WorldConfig.from_dict(d) == w and validate_world_config(d) == d
    # world.toml is the only place its values are written: a table lacking a key is refused
    del d["ball"]["mass_kg"]
    with pytest.raises(ConfigError, match="ball.mass_kg is missing"):
        validate_world_config(d)


def test_missing_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_world(tmp_path / "nope.toml")
