"""A layer's learners against known answers in grid worlds with unit steps."""

from __future__ import annotations

import numpy as np
import pytest

from controller.learning import LayerConfig, LearningError, Transitions
from controller.learning.gridworld import GridWorld
from controller.learning.layer import Layer

GAMMA = 0.8


def known(world: GridWorld, goal: int) -> np.ndarray:
    return np.array([GAMMA ** world.distance(i, goal) for i in range(world.n_states)])


def layer(world: GridWorld, goals: list[int], **kw) -> Layer:
    L = Layer(world.n_states, 9, LayerConfig(gamma=GAMMA, **kw))
    for g in goals:
        L.add_module(g)
    return L


@pytest.mark.parametrize("shape", [(9, 1), (6, 5)])
def test_fitted_g_is_gamma_to_the_distance_from_random_transitions(shape: tuple[int, int]) -> None:
    world = GridWorld(*shape)
    tr = world.random_transitions(6000, seed=3)  # random actions, one cell per step
    goals = [0, world.n_states // 2, world.n_states - 1]
    L = layer(world, goals, learner="fitted", fitted_tol=1e-10)
    rep = L.fit(tr)
    assert rep.converged
    G = L.rep_activations()
    for m, g in enumerate(goals):
        np.testing.assert_allclose(G[m], known(world, g), atol=1e-9)


def test_keep_fits_each_module_on_its_own_transitions_in_one_iteration() -> None:
    # two modules, each without a different random third of the transitions: one fit
    # with keep gives what each module's fit on its own subset gives; a wrong shape fails
    world = GridWorld(6, 5)
    tr = world.random_transitions(4000, seed=8)
    goals = [0, 17]
    keep = np.random.default_rng(2).random((2, len(tr))) > 1 / 3
    both = layer(world, goals, learner="fitted", fitted_tol=1e-12)
    assert both.fit(tr, keep=keep).converged
    for m, g in enumerate(goals):
        alone = layer(world, [g], learner="fitted", fitted_tol=1e-12)
        alone.fit(tr.subset(np.flatnonzero(keep[m])))
        np.testing.assert_allclose(both.Q[m], alone.Q[0], atol=1e-9)
    everything = layer(world, goals, learner="fitted", fitted_tol=1e-12)
    everything.fit(tr)
    assert np.abs(everything.Q - both.Q).max() > 1e-3  # the masks did change the fit
    with pytest.raises(LearningError, match="keep must be"):
        both.fit(tr, keep=keep[:1])


@pytest.mark.parametrize("learner", ["fitted", "online"])
def test_a_discount_per_second_on_top_of_the_step_discount_costs_each_step_its_duration(
    learner: str,
) -> None:
    # a step that moves one cell lasts 0.5 s, gamma 0.8 per step and 0.5 per second: the
    # shortest path's every step is worth 0.8 * 0.5 ** 0.5 in both learners;
    # gamma_per_s = 1 (the default) changes nothing
    world = GridWorld(7, 1, speed=2.0, dt=0.5)  # one cell per 0.5-s frame
    tr = world.random_transitions(3000, seed=6)
    assert tr.dt.min() == 0.5 and tr.dt.max() > 0.5  # a step that stays (a wall) lasts longer
    for per_s, step_value in ((0.5, GAMMA * 0.5**0.5), (1.0, GAMMA)):
        L = layer(
            world, [3], learner=learner, discount_per="step", gamma_per_s=per_s, fitted_tol=1e-10
        )
        if learner == "fitted":
            L.fit(tr)
        else:
            for _ in range(10):
                L.update_online(tr)
        want = [step_value ** world.distance(i, 3) for i in range(world.n_states)]
        np.testing.assert_allclose(
            L.rep_activations()[0], want, atol=1e-9 if learner == "fitted" else 0.02
        )


@pytest.mark.parametrize("form", ["averager", "eq4"])
def test_online_g_approaches_gamma_to_the_distance(form: str) -> None:
    world = GridWorld(7, 1)
    tr = world.random_transitions(2000, seed=4)
    L = layer(world, [3], learner="online", online_form=form, alpha=0.1)
    for _ in range(10):
        L.update_online(tr)
    # one-hot states: eq. (4) and the averager coincide; 0.02 is the step-size noise at alpha 0.1
    np.testing.assert_allclose(L.rep_activations()[0], known(world, 3), atol=0.02)
    assert L.n_updates[0] == 10 * len(tr)


def test_online_update_matches_eq4_written_out() -> None:
    rng = np.random.default_rng(5)
    L = layer(
        GridWorld(9, 9), [10, 40], learner="online", online_form="eq4", alpha=0.3, v_form="eq3"
    )
    L.Q[:] = rng.uniform(0, 0.6, size=L.Q.shape)
    from controller.learning.contrib import State

    s = State(np.array([1, 2, 10, 11]), np.array([0.1, 0.2, 0.3, 0.4]), (11,))
    s2 = State(np.array([20, 21]), np.array([0.25, 0.75]), (21,))
    a = (np.array([4, 5]), np.array([0.6, 0.4]))
    tr = Transitions.from_list([(s, a, s2, 0.5)])
    before = L.Q.copy()
    L.update_online(tr)
    ws, wa = s.dense(81), np.zeros(9)
    wa[a[0]] = a[1]
    for m in range(2):
        q = ws @ before[m] @ wa
        ws2 = s2.dense(81)  # eq. (3) at s' with the Q before the update
        astar = np.zeros(9)
        for i in range(81):
            astar[int(np.argmax(before[m, i]))] += ws2[i]
        vmax = ws2 @ before[m] @ astar
        target = GAMMA**0.5 * vmax
        expected = before[m] + 0.3 * np.outer(ws, wa) * (target - q)
        np.testing.assert_allclose(L.Q[m], expected, atol=1e-12)


def test_mini_batches_of_one_equal_the_sequential_rule_and_batches_stay_bounded() -> None:
    world = GridWorld(6, 6, speed=0.3)
    tr = world.random_transitions(2000, seed=6, hold=(1, 5), mode="frame")
    for form in ("averager", "eq4"):
        a = layer(world, [0, 20], learner="online", online_form=form, online_batch=1)
        b = layer(world, [0, 20], learner="online", online_form=form, online_batch=256)
        a.update_online(tr)
        b.update_online(tr)
        assert np.isfinite(b.Q).all()
        if form == "averager":  # the capped averager never leaves the targets' range
            assert b.Q.min() >= 0.0 and b.Q.max() <= 1.0
        assert np.abs(a.Q - b.Q).max() < 0.5


def test_fit_of_some_modules_leaves_the_others_alone_and_floor_limits_the_horizon() -> None:
    world = GridWorld(20, 1)
    tr = world.random_transitions(5000, seed=7)
    L = layer(world, [0, 19], learner="fitted", value_floor=0.1)
    L.fit(tr, [1])
    assert (L.Q[0] == 0).all()
    G = L.rep_activations()[1]
    d = np.array([world.distance(i, 19) for i in range(20)])
    # beyond the horizon (gamma^d < floor) the module has learned nothing
    assert (G[GAMMA**d < 0.1] == 0).all()
    np.testing.assert_allclose(G[GAMMA**d >= 0.1], (GAMMA**d)[GAMMA**d >= 0.1], atol=1e-9)


def test_bad_transitions_and_states_are_refused() -> None:
    L = Layer(10, 9)
    with pytest.raises(LearningError):
        L.add_module(10)
    L.add_module(1)
    world = GridWorld(12, 1)
    with pytest.raises(LearningError, match="out of range"):
        L.fit(world.random_transitions(50, seed=0))
    with pytest.raises(LearningError):
        Layer(0, 9)


@pytest.mark.parametrize("form", ["averager", "eq4"])
@pytest.mark.parametrize("v_form", ["eq3", "node_max"])
def test_the_batch_path_on_one_transition_is_the_sequential_rule(form: str, v_form: str) -> None:
    from controller.learning.contrib import bottom_state, torque_weights

    rng = np.random.default_rng(8)
    s = bottom_state({"wide": (0.3, 0.6), "omni": (0.9, 0.1)})
    s2 = bottom_state({"wide": (0.35, 0.55), "omni": None})
    tr = Transitions.from_list([(s, torque_weights(0.4, -0.7), s2, 0.4)])
    out = []
    for batch in (1, 256):
        L = Layer(
            162,
            9,
            LayerConfig(
                gamma=0.7,
                learner="online",
                online_form=form,
                v_form=v_form,
                online_batch=batch,
                alpha=0.2,
            ),
        )
        for g in (5, 40, s2.at[0]):
            L.add_module(int(g))
        L.Q[:] = rng.uniform(0, 0.8, size=L.Q.shape) if not out else out[0][1]
        before = L.Q.copy()
        L.update_online(tr)
        out.append((L.Q.copy(), before))
    np.testing.assert_allclose(out[1][0], out[0][0], atol=1e-12)
    assert not np.allclose(out[0][0], out[0][1])  # it did change something


def test_a_terminal_goal_node_is_worth_the_reward_and_takes_no_part_in_the_action() -> None:
    from controller.learning.contrib import State

    # two states on a line, 0 and 1 (the goal): from 0 action 8 reaches the goal; from
    # the goal, the data shows action 0 leading back to 0 (what follows the goal step)
    def tr_of(rows: list[tuple[int, int, int]]) -> Transitions:
        items = [
            (State.one_hot(s), (np.array([a]), np.array([1.0])), State.one_hot(s2), 1.0)
            for s, a, s2 in rows
        ]
        return Transitions.from_list(items)

    tr = tr_of([(0, 8, 1), (1, 0, 0), (1, 0, 0), (0, 4, 0)])
    learned, term = (
        Layer(2, 9, LayerConfig(gamma=0.9, goal_node=g, fitted_tol=1e-9)) for g in GOALS
    )
    for L in (learned, term):
        L.add_module(1)
        L.fit(tr)
    # learned: the goal's row is the value of going back (0.9 * V(0)), below 1
    assert learned.Q[0, 1, 0] == pytest.approx(0.81) and learned.Q[0, 1].max() < 1.0
    # terminal: the goal's row is 1 for every action, the rest as before
    np.testing.assert_allclose(term.Q[0, 1], np.ones(9))
    assert term.Q[0, 0, 8] == pytest.approx(0.9) and learned.Q[0, 0, 8] == pytest.approx(0.9)
    # a state 0.7 at node 0 and 0.3 at the goal: eq. (2) blends the goal's greedy action
    # (back: action 0) in, unless the goal node is terminal
    s = State(np.array([0, 1]), np.array([0.7, 0.3]), (0,))
    np.testing.assert_allclose(learned.greedy(s)[0][[0, 8]], [0.3, 0.7])
    np.testing.assert_allclose(term.greedy(s)[0][[0, 8]], [0.0, 1.0])
    # at the goal alone the node keeps its weight (nothing else to give it to)
    assert term.greedy(State.one_hot(1))[0].sum() == pytest.approx(1.0)
    # the online rule keeps the goal's row at 1 as well
    on = Layer(2, 9, LayerConfig(gamma=0.9, goal_node="terminal", learner="online"))
    on.add_module(1)
    on.update_online(tr)
    np.testing.assert_allclose(on.Q[0, 1], np.ones(9))


GOALS = ("learned", "terminal")
