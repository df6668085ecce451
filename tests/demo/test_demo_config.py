"""The demo's config: a user's file merges over the demo's learning settings key by key."""

from __future__ import annotations

import pytest


def test_demo_config_merges_a_config_files_learning_setting_by_setting(tmp_path) -> None:
    from controller.demo.pipeline import BUDGETS, DEMO_LEARNING, demo_config
    from hal.errors import ConfigError

    f = tmp_path / "my.toml"
    f.write_text("[learning.bottom_layer]\nvalue_floor = 0.002\n")
    cfg = demo_config(0, BUDGETS["default"], str(f))
    bl = cfg["learning"]["bottom_layer"]
    assert bl["value_floor"] == 0.002  # the file's setting is used ...
    assert bl["gamma"] == DEMO_LEARNING["bottom_layer"]["gamma"]  # ... and the demo's others kept
    assert cfg["learning"]["strategy"].items() >= DEMO_LEARNING["strategy"].items()
    cfg = demo_config(0, BUDGETS["default"], None, {"learning": {"bottom_layer": {"gamma": 0.6}}})
    assert cfg["learning"]["bottom_layer"]["gamma"] == 0.6
    assert (
        cfg["learning"]["bottom_layer"]["theta_add"] == DEMO_LEARNING["bottom_layer"]["theta_add"]
    )
    f.write_text("[learning.bottom_layer]\nvalue_floor = 2.0\n")
    with pytest.raises(ConfigError):
        demo_config(0, BUDGETS["default"], str(f))
