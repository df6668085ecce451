"""The flat single-target baseline, and the bottom layer fed with camera features."""

from __future__ import annotations

import numpy as np

from controller.learning import (
    FeatureFrame,
    FlatQ,
    Hierarchy,
    LayerConfig,
    LearningConfig,
    bottom_state,
    frames_to_transitions,
)
from controller.learning.gridworld import GridWorld


def test_flat_learner_reaches_its_target_from_everywhere() -> None:
    world = GridWorld(14, 1, speed=1.0, dt=1 / 30)  # 30 frames per cell, like a camera at 30 Hz
    tr = world.random_transitions(40_000, seed=2, hold=(9, 90), mode="smdp", max_step_s=3.0)
    target = world.state_of((10, 0))
    flat = FlatQ(target, world.n_states, 9, LayerConfig(gamma=0.7))
    assert flat.learn(tr).converged
    assert flat.value(target) == 1.0 and flat.value(world.state_of((0, 0))) < flat.value(
        world.state_of((9, 0))
    )
    for start in (0, 3, 13):
        reached, frames = world.rollout(flat.action, start, 10, 30 * 3 * 14)
        assert reached, start
        assert frames <= 30 * (abs(start - 10) + 1)  # no detour: about the shortest time


def test_bottom_layer_from_a_feature_stream() -> None:
    # both centroids wander over the image planes while random torques are held 0.3-3 s
    rng = np.random.default_rng(0)
    frames, uv, vel, left = [], rng.uniform(0.2, 0.8, 4), np.zeros(4), 0
    tq = (0.0, 0.0)
    for _ in range(6000):
        if left <= 0:
            tq = tuple(rng.uniform(-1, 1, 2))
            vel = np.array([tq[0] - tq[1], tq[0] + tq[1], tq[0] - tq[1], -(tq[0] + tq[1])]) * 0.01
            left = int(rng.integers(9, 91))
        uv = np.clip(uv + vel, 0, 1)
        omni = None if uv[2] > 0.95 else (uv[2], uv[3])  # the goal sometimes leaves one camera
        frames.append(FeatureFrame({"wide": (uv[0], uv[1]), "omni": omni}, tq, 1 / 30))
        left -= 1
    tr = frames_to_transitions(frames)
    assert 0 < len(tr) < len(frames) / 3  # SMDP steps are several frames long
    cfg = LearningConfig.from_dict({"bottom_layer": {"min_updates": 0}})
    h = Hierarchy(cfg)
    rep = h.build_layer(0, tr, max_passes=2)
    L = h.layers[0]
    assert L.n_states == 162 and L.n_actions == 9 and rep.n_modules == L.n_modules >= 2
    assert ((L.goals >= 0) & (L.goals < 162)).all()
    s = bottom_state({"wide": (0.5, 0.5), "omni": (0.5, 0.5)})
    g = L.activations(s)
    assert ((g >= 0) & (g <= 1)).all()
    a = L.greedy(s)
    np.testing.assert_allclose(a.sum(axis=1), 1.0)
