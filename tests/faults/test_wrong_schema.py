"""A payload of another message type is caught, however deep the mismatch."""

from __future__ import annotations

import numpy as np

from controller import messages
from controller.bus import _has_unknown_fields, parse_exit_reports


def _as(topic: str, msg: object) -> object:
    return messages.decode(topic, msg.SerializeToString())  # type: ignore[attr-defined]


def test_other_types_have_unknown_fields_ours_do_not() -> None:
    goal = messages.VisionGoal(tick=7)
    goal.goal_wide.visible, goal.goal_wide.u = True, 0.5
    # top level: a VisionGoal read as a WheelCommand keeps tick 7 and zero torques
    cmd = _as("wheels/command", goal)
    assert (cmd.tick, cmd.left, cmd.right) == (7, 0.0, 0.0)
    assert _has_unknown_fields(cmd)
    # nested: a Clock read as a VisionGoal, a Wheel read as a Blob inside a VisionGoal
    assert _has_unknown_fields(
        _as("vision/goal", messages.Clock(tick=3, period_ns=5, lockstep=True))
    )
    state = messages.WheelStateMsg(tick=1)
    state.left.angle_rad = 1.5  # field 1 double: a Blob's field 1 is a bool
    assert _has_unknown_fields(_as("vision/goal", state))
    # ours, including repeated nested messages and images
    acts = messages.Activations(tick=1)
    acts.layers.add(layer=1, goal_activation=[0.5])
    for topic, msg in (
        ("vision/goal", goal),
        ("learner/activations", acts),
        ("wheels/command", messages.WheelCommand(tick=1, left=0.5)),
        ("camera/wide/image", messages.image_message(np.zeros((4, 4, 3), np.uint8), 1, "wide")),
    ):
        assert not _has_unknown_fields(_as(topic, msg)), topic


def test_exit_reports_are_found_in_a_log() -> None:
    text = (
        "2026 hal INFO x: something\n"
        '2026 hal INFO controller.bus: strata-exit-report {"node": "hal", "drops": {}}\n'
        "2026 hal INFO controller.bus: strata-exit-report {not json\n"
    )
    assert parse_exit_reports(text) == [{"node": "hal", "drops": {}}]
