"""The demo's config: defaults, the budget's learner settings, a user's file and the
overrides, merged setting by setting."""

from __future__ import annotations

import pytest


def test_demo_config_merges_a_config_files_learning_setting_by_setting(tmp_path) -> None:
    from controller.demo.pipeline import BUDGETS, Budget, demo_config
    from controller.learning import LearningConfig
    from hal.errors import ConfigError

    lib = LearningConfig()
    f = tmp_path / "my.toml"
    f.write_text("[learning.bottom_layer]\nvalue_floor = 0.002\n")
    cfg = demo_config(0, BUDGETS["default"], str(f))
    bl = cfg.learning.bottom_layer
    assert bl.value_floor == 0.002  # the file's setting is used ...
    assert bl.gamma == lib.bottom_layer.gamma  # ... and the others kept
    assert cfg.learning.strategy == lib.strategy and cfg.hal.backend == "sim"
    cfg = demo_config(0, BUDGETS["default"], None, {"learning": {"bottom_layer": {"gamma": 0.6}}})
    assert cfg.learning.bottom_layer.gamma == 0.6
    assert cfg.learning.bottom_layer.theta_add == lib.bottom_layer.theta_add
    # a budget's settings sit over the defaults and under the file
    small = Budget("tiny", [1.0], learning={"bottom": {"grid_n": 5}, "upper": {"top_k": 2}})
    f.write_text("[learning.upper]\ntop_k = 4\n")
    cfg = demo_config(7, small, str(f))
    assert cfg.learning.bottom.grid_n == 5 and cfg.learning.upper.top_k == 4
    assert cfg.seed == 7 and cfg.learning.seed == 7
    f.write_text("[learning.bottom_layer]\nvalue_floor = 2.0\n")
    with pytest.raises(ConfigError):
        demo_config(0, BUDGETS["default"], str(f))
