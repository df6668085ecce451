"""Cutting a per-frame stream into per-frame or SMDP transitions."""

from __future__ import annotations

import numpy as np
import pytest

from controller.learning import FeatureFrame, LearningError, frames_to_transitions


def frames_along_u(
    us: list[float | None], torques: list[tuple[float, float]], dt: float = 1 / 30
) -> list[FeatureFrame]:
    return [
        FeatureFrame({"wide": None if u is None else (u, 0.5), "omni": None}, t, dt)
        for u, t in zip(us, torques, strict=True)
    ]


def test_smdp_cut_where_the_nearest_node_changes() -> None:
    # u from 0 to 0.25 in 30 frames: nearest node 0 until u >= 1/16, node 1 until 3/16, then 2
    us = list(np.linspace(0.0, 0.25, 31))
    tq = [(0.5, 0.5)] * 31
    tr = frames_to_transitions(frames_along_u(us, tq), mode="smdp", max_step_s=3.0)
    nodes = [int(np.floor(u * 8 + 0.5)) for u in us]
    changes = [k for k in range(1, 31) if nodes[k] != nodes[k - 1]]
    # one transition per change of the nearest node, and the tail up to the last frame
    ends = [*changes, 30]
    assert len(tr) == len(ends) == 3
    np.testing.assert_allclose(tr.dt, np.diff([0, *ends]) / 30)
    assert [int(x) for x in tr.s2_at[:, 0]] == [4 * 9 + nodes[e] for e in ends]
    assert [int(x) for x in tr.s2_at[:, 0]] == [37, 38, 38]


def test_smdp_cut_at_action_change_and_max_duration() -> None:
    us = [0.5] * 200  # never moves
    tq = [(1.0, 1.0)] * 100 + [(-1.0, 0.0)] * 100
    tr = frames_to_transitions(frames_along_u(us, tq), mode="smdp", max_step_s=1.0)
    # 30-frame steps (1 s) while the action holds, cut at the change at frame 100
    assert tr.dt[:3] == pytest.approx([1.0, 1.0, 1.0])
    assert tr.dt[3] == pytest.approx(10 / 30)
    assert tr.a_w[3] @ (tr.a_idx[3] == 8) == pytest.approx(1.0)  # action (1, 1) is index 8
    assert tr.a_w[4] @ (tr.a_idx[4] == 1) == pytest.approx(1.0)  # action (-1, 0) is index 1
    assert tr.dt.sum() == pytest.approx(199 / 30)


def test_per_frame_cut_and_unknown_states_are_dropped() -> None:
    us = [0.1, 0.2, None, None, 0.4, 0.5]
    tq = [(0.0, 0.0)] * 6
    tr = frames_to_transitions(frames_along_u(us, tq), mode="frame")
    assert len(tr) == 2  # 0.1->0.2 and 0.4->0.5; nothing from or into an unknown state
    tr2 = frames_to_transitions(frames_along_u(us, tq), mode="smdp")
    assert np.isfinite(tr2.dt).all() and (tr2.s_w.sum(axis=1) == pytest.approx(1.0))


def test_identical_data_gives_identical_transitions_and_bad_frames_are_refused() -> None:
    rng = np.random.default_rng(0)
    us = list(rng.uniform(0, 1, 300))
    tq = [tuple(rng.uniform(-1, 1, 2))] * 300
    a = frames_to_transitions(frames_along_u(us, tq))
    b = frames_to_transitions(frames_along_u(us, tq))
    for f in a.FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    with pytest.raises(LearningError, match="torques"):
        frames_to_transitions(frames_along_u([0.1, 0.2], [(2.0, 0.0)] * 2))
    with pytest.raises(LearningError, match="duration"):
        frames_to_transitions(frames_along_u([0.1, 0.2], [(0.0, 0.0)] * 2, dt=-1.0))
