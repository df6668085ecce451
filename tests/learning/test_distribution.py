"""Self-distribution of goal states: add, move and delete, each shown with why it fired."""

from __future__ import annotations

import numpy as np
import pytest

from controller.learning import Hierarchy, LayerConfig, LearningConfig, distribute
from controller.learning.gridworld import GridWorld
from controller.learning.layer import Layer

GAMMA = 0.8


def fitted_layer(world: GridWorld, goals: list[int], **kw) -> tuple[Layer, object]:
    cfg = LayerConfig(gamma=GAMMA, min_updates=0, v_form="node_max", **kw)
    L = Layer(world.n_states, 9, cfg)
    for g in goals:
        L.add_module(g)
    tr = world.random_transitions(4000, seed=11)
    L.fit(tr)
    return L, tr


def test_add_fires_where_no_other_module_is_active() -> None:
    world = GridWorld(12, 1)
    L, _ = fitted_layer(world, [0], theta_add=0.7)
    assert distribute(L, world.state_of((1, 0))) is None  # g = 0.8 there: covered
    ev = distribute(L, world.state_of((8, 0)), step=42)
    assert ev is not None and ev.kind == "add" and ev.goal == 8 and ev.step == 42
    # why: the best other activation at S_neighbor = {8} is gamma^8 < theta_add
    assert ev.neighbors == [8]
    assert ev.value == pytest.approx(GAMMA**8) and ev.value < ev.threshold == 0.7
    assert L.n_modules == 2 and L.goals.tolist() == [0, 8] and ev.module_id == 1


def test_move_fires_toward_the_least_covered_neighbour() -> None:
    world = GridWorld(12, 1, blur=0.6)  # neighbours weigh 0.3 > T: S_neighbor = {4, 5, 6}
    L, _ = fitted_layer(world, [5, 7], theta_add=0.5, theta_del=0.95)
    G = L.rep_activations()
    ev = distribute(L, world.state_of((5, 0)))
    assert ev is not None and ev.kind == "move"
    assert ev.neighbors == [4, 5, 6] and ev.old_goal == 5 and ev.goal == 4
    # why: the other module (goal 7) covers 4 least, less than the module's own goal 5
    np.testing.assert_allclose(ev.v_noquery, G[1, [4, 5, 6]])
    assert ev.value == pytest.approx(min(ev.v_noquery)) and ev.value < G[1, 5]
    assert L.goals.tolist() == [4, 7] and (L.Q[0] == 0).all() and L.n_updates[0] == 0


def test_delete_fires_where_others_cover_every_neighbour() -> None:
    world = GridWorld(12, 1, blur=0.6)
    L, _ = fitted_layer(world, [4, 5, 6], theta_add=0.5, theta_del=0.6)
    G = L.rep_activations()
    ev = distribute(L, world.state_of((5, 0)))
    assert ev is not None and ev.kind == "delete" and ev.old_goal == 5 and ev.module_id == 1
    # why: without module 1 the weakest activation over {4, 5, 6} is still above theta_del
    others = G[[0, 2]][:, [4, 5, 6]].max(axis=0)
    np.testing.assert_allclose(ev.v_noquery, others)
    assert ev.value == pytest.approx(others.min()) and ev.value > ev.threshold == 0.6
    assert L.goals.tolist() == [4, 6]


def test_a_newborn_module_is_not_judged_until_it_has_learned() -> None:
    world = GridWorld(12, 1)
    L = Layer(world.n_states, 9, LayerConfig(gamma=GAMMA, min_updates=100))
    L.add_module(0)
    # Q = 0 everywhere: judged now it would add a module at every state
    assert distribute(L, world.state_of((6, 0))) is None
    L.fit(world.random_transitions(500, seed=1))  # n_updates = 500 >= 100
    assert distribute(L, world.state_of((6, 0))).kind == "add"


def nn_spacing_cv(world: GridWorld, goals: np.ndarray) -> float:
    d = np.array([min(world.distance(a, b) for b in goals if b != a) for a in goals])
    return float(d.std() / d.mean())


@pytest.mark.parametrize("shape", [(30, 1), (12, 12)])
def test_self_distribution_spreads_goals_evenly_and_settles(shape: tuple[int, int]) -> None:
    world = GridWorld(*shape, blur=0.6)
    cfg = LearningConfig.from_dict(
        {
            "bottom_layer": {
                **LayerConfig().to_dict(),  # a generic layer, as the grid world measured
                "gamma": GAMMA,
                "theta_add": 0.5,
                "theta_del": 0.9,
                "min_updates": 0,
                "v_form": "node_max",
            }
        }
    )
    h = Hierarchy(cfg, world.n_states, 9)
    rep = h.build_layer(0, world.random_transitions(8000, seed=1, hold=(1, 3)), max_passes=6)
    goals = h.layers[0].goals
    assert rep.settled and rep.n_modules >= 5 and rep.kinds()["add"] == rep.n_modules
    cv = nn_spacing_cv(world, goals)
    rng = np.random.default_rng(0)
    random_cv = np.mean(
        [
            nn_spacing_cv(world, rng.choice(world.n_states, goals.size, replace=False))
            for _ in range(50)
        ]
    )
    # measured: CV 0.13 (corridor), 0.14 (grid) against 0.67 and 0.51 for random goals
    assert cv < 0.25 and cv < 0.5 * random_cv
    # every state is within reach of some goal: the largest gap is bounded by theta_add
    far = max(min(world.distance(s, g) for g in goals) for s in range(world.n_states))
    assert GAMMA**far >= 0.5 * GAMMA


def test_live_extension_and_the_online_learner_build_the_same_kind_of_layer() -> None:
    world = GridWorld(30, 1)
    tr = world.random_transitions(6000, seed=2)
    first, second = tr.subset(slice(0, 1500)), tr.subset(slice(1500, None))
    results = {}
    for learner in ("fitted", "online"):
        cfg = LearningConfig.from_dict(
            {
                "bottom_layer": {
                    "gamma": GAMMA,
                    "theta_add": 0.5,
                    "min_updates": 0,
                    "learner": learner,
                    "alpha": 0.5,
                }
            }
        )
        h = Hierarchy(cfg, world.n_states, 9)
        ev1 = h.extend_bottom(first)  # the first call builds the layer
        ev2 = h.extend_bottom(second)
        assert ev1 and ev1[0].kind == "add" and all(e.layer == 0 for e in ev1 + ev2)
        assert len(h.data[0]) == len(tr)
        goals = np.sort(h.layers[0].goals)
        results[learner] = goals
        # modules cover the corridor: every cell within 3 of a goal (gamma^3 = 0.51 >= theta_add)
        assert max(min(abs(c - g) for g in goals) for c in range(30)) <= 3
        assert json_ok(ev1[-1].to_dict())
    # online values lag the fitted solution while they learn, so they call for more
    # modules (measured: 7 fitted, 11 online with alpha 0.5 on 6000 steps)
    assert len(results["online"]) >= len(results["fitted"])


def json_ok(d: dict) -> bool:
    import json

    return bool(json.dumps(d))
