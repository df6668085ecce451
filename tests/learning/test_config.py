"""Settings: defaults from ALGORITHM.md, validation with clear messages, round trip."""

from __future__ import annotations

import pytest

from controller.learning import LearningConfig, LearningConfigError
from hal.errors import ConfigError


def test_defaults_follow_the_algorithm_page() -> None:
    c = LearningConfig()
    assert (
        c.bottom.grid_n == 9 and c.bottom.cameras == ("wide", "omni") and c.bottom.max_step_s == 3.0
    )
    b = c.bottom_layer
    assert (b.gamma, b.discount_per, b.contribution_threshold, b.theta_add, b.theta_del) == (
        0.7,
        "second",
        0.1,
        0.8,
        0.95,
    )
    assert b.learner == "fitted" and c.bottom.cut == "smdp"
    assert c.strategy.theta_q == 0.5 and c.upper_layer.discount_per == "step"


def test_from_dict_merges_and_round_trips() -> None:
    c = LearningConfig.from_dict(
        {"seed": 7, "bottom_layer": {"theta_add": 0.6}, "upper": {"top_k": 3}}
    )
    assert c.seed == 7 and c.bottom_layer.theta_add == 0.6 and c.upper.top_k == 3
    assert c.upper_layer.discount_per == "step"  # a partial table keeps the other defaults
    assert LearningConfig.from_dict(c.to_dict()) == c


@pytest.mark.parametrize(
    ("d", "msg"),
    [
        ({"bottom_layer": {"gamma": 1.5}}, "bottom_layer.gamma must be in"),
        ({"bottom_layer": {"learner": "magic"}}, "learner must be one of fitted, online"),
        ({"bottom_layer": {"thetaadd": 0.5}}, "unknown setting learning.bottom_layer.thetaadd"),
        ({"upper": {"top_k": 0}}, "upper.top_k must be an integer >= 1"),
        ({"seed": -1}, "seed must be a non-negative integer"),
        ({"strategy": {"theta_q": "high"}}, "strategy.theta_q must be a number"),
        ({"bottom": 3}, "learning.bottom must be a table"),
    ],
)
def test_bad_settings_say_what_was_expected(d: dict, msg: str) -> None:
    with pytest.raises(LearningConfigError, match=msg):
        LearningConfig.from_dict(d)
    with pytest.raises(ConfigError):
        LearningConfig.from_dict(d)
