"""Settings: the measured defaults, checks with one-line messages, round trip."""

from __future__ import annotations

import pytest

from controller.learning import LayerConfig, LearningConfig, LearningConfigError
from hal.errors import ConfigError


def test_defaults_are_the_measured_settings() -> None:
    c = LearningConfig()
    assert (
        c.bottom.grid_n == 9 and c.bottom.cameras == ("wide", "omni") and c.bottom.max_step_s == 3.0
    )
    b = c.bottom_layer
    # 0.9 per SMDP step (docs/evaluation.md), not ALGORITHM.md's 0.7 per second
    assert (b.gamma, b.discount_per, b.theta_add, b.move_margin) == (0.9, "step", 0.85, 0.05)
    assert (b.fitted_max_iter, b.fitted_tol, b.contribution_threshold, b.theta_del) == (
        60,
        1e-3,
        0.1,
        0.95,
    )
    assert b.learner == "fitted" and c.bottom.cut == "smdp"
    u = c.upper_layer
    assert (u.gamma, u.discount_per, u.min_updates, u.fitted_max_iter) == (0.7, "step", 20, 100)
    assert c.strategy.theta_q == 0.5 and c.strategy.require_progress is False
    # a layer on its own keeps ALGORITHM.md's generic values (the grid-world tests')
    assert (LayerConfig().gamma, LayerConfig().discount_per) == (0.7, "second")


def test_the_demo_passes_exactly_the_defaults() -> None:
    from controller.demo.pipeline import BUDGETS, demo_config

    for b in BUDGETS.values():
        assert b.learning == {} and demo_config(3, b).learning == LearningConfig(seed=3)


def test_from_dict_merges_and_round_trips() -> None:
    c = LearningConfig.from_dict(
        {"seed": 7, "bottom_layer": {"theta_add": 0.6}, "upper": {"top_k": 3}}
    )
    assert c.seed == 7 and c.bottom_layer.theta_add == 0.6 and c.upper.top_k == 3
    assert c.bottom_layer.gamma == 0.9  # a partial table keeps the other defaults
    # ... the defaults of that field, not the class's: upper_layer keeps its own
    u = LearningConfig.from_dict({"upper_layer": {"theta_del": 0.9}}).upper_layer
    assert (u.theta_del, u.discount_per, u.min_updates) == (0.9, "step", 20)
    assert LearningConfig.from_dict(c.to_dict()) == c
    assert c.to_dict()["bottom"]["cameras"] == ["wide", "omni"]  # TOML/JSON content


@pytest.mark.parametrize(
    ("d", "msg"),
    [
        ({"bottom_layer": {"gamma": 1.5}}, "learning.bottom_layer.gamma must be in (0, 1), got 1.5"),
        ({"bottom_layer": {"learner": "magic"}}, "learning.bottom_layer.learner must be one of 'fitted', 'online', got 'magic'"),
        ({"bottom_layer": {"thetaadd": 0.5}}, "unknown setting learning.bottom_layer.thetaadd; known here: gamma,"),
        ({"upper": {"top_k": 0}}, "learning.upper.top_k must be an integer >= 1, got 0"),
        ({"seed": -1}, "learning.seed must be an integer >= 0, got -1"),
        ({"seed": True}, "learning.seed must be an integer >= 0, got True"),
        ({"strategy": {"theta_q": "high"}}, "learning.strategy.theta_q must be in [0, 1], got 'high'"),
        ({"strategy": {"require_progress": 1}}, "learning.strategy.require_progress must be true or false, got 1"),
        ({"bottom": 3}, "learning.bottom must be a table, got 3"),
        ({"bottom": {"cameras": ["wide", "wide"]}}, "learning.bottom.cameras must be distinct camera names"),
        ({"bottom": {"torque_levels": 5}}, "learning.bottom.torque_levels must be one of 3, got 5"),
    ],
)  # fmt: skip
def test_bad_settings_are_one_line_naming_the_key(d: dict, msg: str) -> None:
    with pytest.raises(LearningConfigError) as exc:
        LearningConfig.from_dict(d)
    assert str(exc.value).startswith(msg) and "\n" not in str(exc.value)
    with pytest.raises(ConfigError):  # catchable as the project's config error too
        LearningConfig.from_dict(d)


def test_built_directly_the_same_checks_run() -> None:
    with pytest.raises(LearningConfigError, match="gamma must be in"):
        LayerConfig(gamma=0.0)
    assert LayerConfig(fitted_max_iter=5).fitted_max_iter == 5
    assert isinstance(LayerConfig(alpha=1).alpha, float)  # an int is taken for a float
    c = LearningConfig()
    with pytest.raises(LearningConfigError, match="gamma"):
        c.bottom_layer.gamma = 2.0  # an attribute set by hand is checked as it is set
    assert c.validate() is c
