"""The bottom layer's range block over the omni goal's area (``[learning.bottom]
omni_range``): known answers, no module's goal in it, and nothing changes while it is off."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.learning import Hierarchy, LearningConfig, LearningError
from controller.learning.contrib import AREA_KEY, RangeGrid, block_sizes
from controller.learning.errors import LearningConfigError
from controller.learning.transitions import FeatureFrame, bottom_transitions
from controller.task import Features, Target

R = RangeGrid(5, 100.0, 1600.0)  # nodes at 100, 200, 400, 800, 1600 px (log-spaced)


def test_nodes_are_log_spaced_and_the_ends_clamp() -> None:
    assert [R.nearest(a) for a in (100, 200, 400, 800, 1600)] == [0, 1, 2, 3, 4]
    assert R.nearest(10) == 0 and R.nearest(1e6) == 4
    idx, w = R.weights(math.sqrt(200 * 400))  # half-way in log between nodes 1 and 2
    assert list(idx) == [1, 2] and w == pytest.approx([0.5, 0.5])
    with pytest.raises(LearningError):
        RangeGrid(1, 1.0, 2.0)
    with pytest.raises(LearningError):
        RangeGrid(3, 5.0, 5.0)


def test_the_block_follows_the_cameras_and_weighs_as_one_more_camera() -> None:
    lc = LearningConfig()
    lc.bottom.omni_range = 5
    lc.bottom.omni_range_px = (100.0, 1600.0)
    b = lc.bottom
    assert block_sizes(b.cameras, b.grid_n, None, b.area()) == [81, 81, 5]
    assert b.n_states == 167
    views = Features((0.5, 0.5), (0.5, 0.06), 400.0).views()
    assert views[AREA_KEY] == (400.0, 0.0)
    s = b.state(views)
    assert s is not None and s.w.sum() == pytest.approx(1.0)
    dense = s.dense(b.n_states)
    assert dense[162:].sum() == pytest.approx(1 / 3)  # three blocks, a third each
    assert dense[162 + 2] == pytest.approx(1 / 3)  # on node 2 (400 px), after both cameras
    assert all(i < 162 for i in s.at)  # its weights alone: the robot is "at" camera nodes
    b.omni_range_cut = True
    assert 162 + 2 in b.state(views).at  # ... unless it cuts steps too
    # the omni camera blind: no range node (the area is the omni camera's)
    s2 = b.state(Features((0.5, 0.5), None, 400.0).views())
    assert s2 is not None and all(i < 81 for i in s2.at)
    # a record without the area (made before it was kept) gets no range node either
    s3 = b.state(Features(None, (0.5, 0.06)).views())
    assert s3 is not None and all(i < 162 for i in s3.at)


def test_off_by_default_the_area_changes_nothing() -> None:
    b = LearningConfig().bottom
    assert b.area() is None and b.n_states == 162
    with_area = b.state(Features((0.4, 0.6), (0.5, 0.06), 400.0).views())
    without = b.state(Features((0.4, 0.6), (0.5, 0.06)).views())
    assert with_area is not None and without is not None
    assert with_area.key == without.key and np.array_equal(with_area.w, without.w)


def test_with_the_cut_a_range_change_ends_an_smdp_step_and_no_module_aims_at_it() -> None:
    lc = LearningConfig()
    lc.bottom.omni_range = 5
    lc.bottom.omni_range_px = (100.0, 1600.0)
    lc.bottom.omni_range_cut = True
    # driving straight at the goal far away: the omni centroid stays on one node while
    # the area grows; each range node crossed ends a step
    frames = [
        FeatureFrame(Features(None, (0.5, 0.05), 100.0 * 1.1**k).views(), (1.0, 1.0), 0.1)
        for k in range(30)
    ]
    tr = bottom_transitions(frames, lc.bottom)
    ends = {tuple(int(x) for x in row if x >= 0) for row in tr.s2_at}
    assert len(tr) >= 4 and len(ends) >= 4  # the range nodes 0.. crossed, one omni node
    assert len({e[0] for e in ends}) == 1
    h = Hierarchy(lc)
    assert h.n_bottom_goal_states == 162
    h.build_layer(0, tr, max_passes=2, seed=0)
    assert h.layers[0].n_modules >= 1
    assert (h.layers[0].goals < 162).all()


def test_a_target_keeps_its_area_through_its_record() -> None:
    t = Target("t", Features((0.5, 0.6), (0.5, 0.2), 2055.0), (3.5, 0.0, 0.0))
    assert Target.from_dict(t.to_dict()) == t
    old = {"name": "t", "features": {"wide": [0.5, 0.6], "omni": [0.5, 0.2]}, "pose": None}
    assert Target.from_dict(old).features.omni_area is None


def test_without_the_cut_a_drive_through_the_range_is_one_step_ending_nearer() -> None:
    lc = LearningConfig()
    lc.bottom.omni_range = 5
    lc.bottom.omni_range_px = (100.0, 1600.0)
    frames = [
        FeatureFrame(Features(None, (0.5, 0.05), 100.0 * 1.1**k).views(), (1.0, 1.0), 0.1)
        for k in range(25)
    ]
    tr = bottom_transitions(frames, lc.bottom)
    assert len(tr) == 1  # one node, one action, 2.4 s < max_step_s
    s, s2 = tr.state(0, "s"), tr.state(0, "s2")
    far, near = s.dense(167)[162:], s2.dense(167)[162:]
    assert np.argmax(far) == 0 and np.argmax(near) == 3  # 100 px -> 985 px: nearer


def _product() -> LearningConfig:
    lc = LearningConfig()
    lc.bottom.omni_range = 3
    lc.bottom.omni_range_px = (90.0, 900.0)  # nodes at 90, 285, 900 px: > 5.7 m, 2.8-5.7 m, nearer
    lc.bottom.omni_range_product = True
    return lc


def test_the_product_splits_each_omni_node_by_range_and_adds_no_block() -> None:
    b = _product().bottom
    assert block_sizes(b.cameras, b.grid_n, None, b.area()) == [81, 243] and b.n_states == 324
    # straight ahead and far (omni node 4 of the top row): the same omni node at 8 m and
    # at 4 m is two states, each a product cell 81 + 3 * node + range node
    far = b.state(Features(None, (0.5, 0.0), 82.0).views())
    mid = b.state(Features(None, (0.5, 0.0), 292.0).views())
    assert far is not None and mid is not None
    assert far.at == (81 + 3 * 4 + 0,) and mid.at == (81 + 3 * 4 + 1,)
    # the weights are the product of the omni node's and the range node's: the whole
    # weight here on the one omni node, split over two range nodes half-way in log area
    half = b.state(Features(None, (0.5, 0.0), math.sqrt(90 * 285.0)).views())
    assert half is not None
    d = half.dense(b.n_states)
    assert d[81 + 12] == pytest.approx(0.5, abs=1e-3) and d[81 + 13] == pytest.approx(0.5, abs=1e-3)
    # with both cameras a half each, the omni half spread over its cells
    both = b.state(Features((0.5, 0.6), (0.5, 0.2), 2055.0).views())
    assert both is not None and both.w.sum() == pytest.approx(1.0)
    assert both.dense(b.n_states)[81:].sum() == pytest.approx(0.5)


def test_the_product_needs_the_area_and_its_nodes() -> None:
    b = _product().bottom
    with pytest.raises(LearningError, match="omni_area"):
        b.state(Features(None, (0.5, 0.1)).views())
    assert b.state(Features((0.5, 0.5), None).views()) is not None  # omni blind: no area needed
    lc = LearningConfig()
    lc.bottom.omni_range_product = True
    with pytest.raises(LearningConfigError, match="omni_range >= 2"):
        lc.bottom.area()


def test_with_the_product_a_drive_on_far_from_the_goal_is_a_chain_of_goals() -> None:
    lc = _product()
    frames = [
        FeatureFrame(Features(None, (0.5, 0.0), 80.0 * 1.1**k).views(), (1.0, 1.0), 0.1)
        for k in range(30)
    ]
    tr = bottom_transitions(frames, lc.bottom)
    ends = [tuple(int(x) for x in row if x >= 0) for row in tr.s2_at]
    # one omni node, its range cells crossed (the last step ends with the stream)
    assert ends[:2] == [(81 + 13,), (81 + 14,)] and set(ends) == {(81 + 13,), (81 + 14,)}
    h = Hierarchy(lc)
    assert h.n_bottom_goal_states == 324  # every cell may be a goal
    h.build_layer(0, tr, max_passes=2, seed=0)
    assert h.layers[0].n_modules >= 1 and (h.layers[0].goals >= 81).all()
    from controller.learning.contrib import node_steps

    b = lc.bottom
    assert node_steps((81 + 12,), (81 + 14,), b.cameras, b.grid_n, None, b.area()) == 2.0
    assert node_steps((81 + 12,), (81 + 3 * 5 + 0,), b.cameras, b.grid_n, None, b.area()) == 1.0
