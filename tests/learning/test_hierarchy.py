"""Layering in a corridor too long for one bottom module's horizon, and the task strategy there."""

from __future__ import annotations

import numpy as np
import pytest

from controller.learning import Hierarchy, LayerConfig, LearningConfig, LearningError, TaskStrategy
from controller.learning.gridworld import GridWorld

LENGTH = 48  # cells; a bottom module's horizon is 10 cells (gamma 0.8, value floor 0.1)
# The grid world's settings: a generic layer's (LayerConfig's class defaults, per-second
# discount; the library's bottom defaults are the simulator's measured ones) and the
# strategy's progress test.
CFG = {
    "seed": 3,
    "bottom_layer": {
        **LayerConfig().to_dict(),
        "gamma": 0.8,
        "value_floor": 0.1,
        "theta_add": 0.5,
        "theta_del": 0.95,
        "min_updates": 0,
        "v_form": "node_max",
    },
    "upper_layer": {
        **LayerConfig().to_dict(),
        "gamma": 0.7,
        "discount_per": "step",
        "value_floor": 0.0,
        "theta_add": 0.45,
        "theta_del": 0.9,
        "min_updates": 0,
        "v_form": "node_max",
    },
    "upper": {"top_k": 1, "stall_s": 6.0, "step_max_s": 60.0, "explore_min_g": 0.3},
    "strategy": {"theta_q": 0.5, "require_progress": True},
}


def build(
    seed: int = 3, steps_per_layer: int = 700, n_bottom: int = 12000, length: int = LENGTH
) -> tuple[Hierarchy, GridWorld, list]:
    world = GridWorld(length, 1)
    h = Hierarchy(LearningConfig.from_dict({**CFG, "seed": seed}), world.n_states, 9)
    reports = [h.build_layer(0, world.random_transitions(n_bottom, seed=seed, hold=(1, 3)))]
    while h.needs_layer():
        lv = len(h.layers)
        ex = h.explorer(lv)
        s, _ = world.reset(seed=seed + lv)
        for _ in range(50 * steps_per_layer):
            if len(ex.items) >= steps_per_layer:
                break
            s, *_ = world.step(ex.step(s, world.dt).action)
        reports.append(h.build_layer(lv, ex.transitions()))
    return h, world, reports


@pytest.fixture(scope="module")
def built() -> tuple[Hierarchy, GridWorld, list]:
    return build()


def test_layers_stack_until_one_module(built) -> None:
    h, world, reports = built
    counts = [L.n_modules for L in h.layers]
    assert len(h.layers) >= 2 and counts[-1] == 1
    assert all(a > b for a, b in zip(counts, counts[1:], strict=False))  # each layer smaller
    assert all(r.settled for r in reports)
    # the bottom layer cannot span the corridor: a module knows only ~10 cells around its goal
    G0 = h.layers[0].rep_activations()
    assert (G0 > 0).sum(axis=1).max() <= 2 * 10 + 1


def far_pairs(h: Hierarchy, world: GridWorld, n: int = 12) -> list[tuple[int, int]]:
    """Starts at least half the corridor away from targets at bottom goals (target poses)."""
    rng = np.random.default_rng(0)
    goals = h.layers[0].goals
    out = []
    while len(out) < n:
        target = int(rng.choice(goals))
        start = int(rng.integers(world.n_states))
        if world.distance(start, target) >= LENGTH // 2:
            out.append((start, target))
    return out


def rollout(h: Hierarchy, world: GridWorld, start: int, target: int, max_level: int | None):
    strat = TaskStrategy(h, world.state_of(world.xy(target)), max_level=max_level)
    decisions = []

    def policy(s):
        d = strat.decide(s)
        decisions.append(d)
        return d.action

    reached, steps = world.rollout(policy, start, target, 3 * LENGTH)
    return reached, steps, decisions


def test_strategy_reaches_far_targets_by_climbing_and_descending_and_bottom_only_does_not(
    built,
) -> None:
    h, world, _ = built
    pairs = far_pairs(h, world)
    layered = [rollout(h, world, a, b, None) for a, b in pairs]
    bottom = [rollout(h, world, a, b, 0) for a, b in pairs]
    ok_layered = sum(r[0] for r in layered)
    ok_bottom = sum(r[0] for r in bottom)
    assert ok_layered >= 0.9 * len(pairs), f"layered strategy reached {ok_layered}/{len(pairs)}"
    assert ok_bottom <= 0.1 * len(pairs), f"bottom-only strategy reached {ok_bottom}/{len(pairs)}"
    for reached, _, decisions in layered:
        if not reached:
            continue
        first, last = decisions[0], decisions[-1]
        # at the start the bottom module nearest the target cannot reach it: climbed
        assert not first.layers[0].can and first.chosen_level >= 1
        assert first.layers[first.chosen_level].candidate_q >= 0.5 or "knows" in first.reason
        # near the end control has passed down to the bottom layer
        assert last.chosen_level == 0
        levels = [d.chosen_level for d in decisions]
        assert levels.index(0) > 0
        # one active module per layer up to the chosen one, none above
        for d in decisions:
            act = d.active()
            assert all(a is not None for a in act[: d.chosen_level + 1])
            assert all(a is None for a in act[d.chosen_level + 1 :])


def test_decisions_are_plain_records(built) -> None:
    h, world, _ = built
    strat = TaskStrategy(h, world.state_of((h.layers[0].goals[0] % LENGTH, 0)))
    d = strat.decide(world.state_of((0, 0)))
    rec = d.to_dict()
    import json

    assert json.loads(json.dumps(rec)) == rec  # publishable as is
    assert set(rec) >= {"torques", "chosen_level", "reason", "layers"}
    assert len(rec["layers"]) == len(h.layers)
    assert len(rec["layers"][0]["activations"]) == h.layers[0].n_modules
    assert strat.decide(None).chosen_level is None and strat.decide(None).torques == (0.0, 0.0)


def test_explorer_runs_lower_modules_and_is_repeatable(built) -> None:
    h, world, _ = built

    def explore(seed: int):
        ex = h.explorer(1, seed=seed)
        s, _ = world.reset(seed=1)
        for _ in range(600):
            st = ex.step(s, world.dt)
            assert st.reason in ("", "interlude", "reached", "stalled", "time", "unknown")
            s, *_ = world.step(st.action)
        return ex

    a, b = explore(5), explore(5)
    ta, tb = a.transitions(), b.transitions()
    assert len(ta) > 20 and a.outcomes == b.outcomes
    for f in ta.FIELDS:
        np.testing.assert_array_equal(getattr(ta, f), getattr(tb, f))
    # upper actions are one-hot "activate lower module j"; most steps reach that module's goal
    assert (ta.a_w[:, 0] == 1.0).all() and a.outcomes["reached"] > 0.5 * len(ta)
    reached = ta.s2_at[:, 0] >= 0
    assert (ta.s2_at[reached, 0] == ta.a_idx[reached, 0]).mean() > 0.9


def test_same_seed_same_hierarchy_and_bad_requests_are_refused() -> None:
    h1, _, _ = build(seed=4, steps_per_layer=150, n_bottom=3000, length=24)
    h2, _, _ = build(seed=4, steps_per_layer=150, n_bottom=3000, length=24)
    assert [L.goals.tolist() for L in h1.layers] == [L.goals.tolist() for L in h2.layers]
    for a, b in zip(h1.layers, h2.layers, strict=True):
        np.testing.assert_array_equal(a.Q, b.Q)
    with pytest.raises(LearningError):
        h1.build_layer(len(h1.layers) + 1, h1.data[0])
    with pytest.raises(LearningError):
        h1.explorer(0)


def test_of_two_modules_at_the_target_the_wider_one_leads_and_the_other_finishes(built) -> None:
    """A target at two nodes (as with two cameras) where two bottom modules have their
    goals: the module whose value covers more leads; at its goal the other finishes."""
    import copy

    from controller.learning.contrib import State

    h = copy.deepcopy(built[0])
    L0 = h.layers[0]
    # a is the later module: np.argmax's first index alone would pick b
    a, b = 1, 0
    ga, gb = int(L0.goals[a]), int(L0.goals[b])
    # module b knows only its own goal's neighbourhood: a narrower value than a's
    keep = np.abs(np.arange(L0.n_states) - gb) <= 1
    L0.Q[b, ~keep] = 0.0
    assert L0.Q[a].max(axis=1).mean() > L0.Q[b].max(axis=1).mean()
    target = State(np.array([ga, gb]), np.array([0.5, 0.5]), (ga, gb))
    strat = TaskStrategy(h, target, max_level=0)
    assert strat.candidates[0] == a and strat.finishers == [b]
    # at a's goal, not b's: module b runs
    at_a = State(np.array([ga]), np.array([1.0]), (ga,))
    d = strat.decide(at_a)
    assert d.layers[0].active_index == b and "finishes" in d.reason, d.reason
    # elsewhere (at neither goal) the leader runs
    far = next(n for n in range(L0.n_states) if abs(n - ga) > 3 and abs(n - gb) > 3)
    d = strat.decide(State(np.array([far]), np.array([1.0]), (far,)))
    assert d.layers[0].active_index == a and "finishes" not in d.reason
    # at both goals: nothing is missing, the leader's rule applies
    both = strat.decide(target)
    assert both.layers[0].active_index == a and "finishes" not in both.reason
    # a target at no module's goal has no finishers, whatever ties its activations have
    off = next(n for n in range(L0.n_states) if n not in set(L0.goals.tolist()))
    lone = TaskStrategy(h, State(np.array([off]), np.array([1.0]), (off,)), max_level=0)
    assert lone.finishers == []


def test_build_layer_reports_progress_through_each_pass() -> None:
    world = GridWorld(12, 1)
    h = Hierarchy(LearningConfig.from_dict(CFG), world.n_states, 9)
    tr = world.random_transitions(400, seed=1, hold=(1, 3))
    calls: list[tuple[int, int, int, int]] = []
    rep = h.build_layer(0, tr, max_passes=3, on_step=lambda *a: calls.append(a))
    done = [p * N + n for p, n, N, _ in calls]
    assert done == sorted(done) and all(len(tr) == N for _, _, N, _ in calls)
    # a call after every add or move (the slow refits), not only every 64 states
    refits = sum(e.kind in ("add", "move") for e in rep.events) - 1  # the first module's is before
    assert len(calls) >= refits + rep.passes
    # every pass run ends with a call at its last state, holding the module count then
    ends = [c for c in calls if c[1] == c[2]]
    assert [c[0] for c in ends] == list(range(rep.passes))
    assert ends[-1][3] == rep.n_modules == h.layers[0].n_modules


def test_a_committed_upper_choice_keeps_its_lower_module_until_at_its_goal(built) -> None:
    h, world, _ = built
    pairs = far_pairs(h, world)
    ok, committed_runs = 0, 0
    for start, target in pairs:
        strat = TaskStrategy(h, world.state_of(world.xy(target)), commit_steps=40)
        decisions = []

        def policy(s, strat=strat, decisions=decisions):
            d = strat.decide(s)
            decisions.append((s, d))
            return d.action

        reached, _ = world.rollout(policy, start, target, 3 * LENGTH)
        ok += reached
        # while a choice is committed, the layer below it runs one module, not at its goal
        run: list[int] = []
        for s, d in decisions:
            if "committed" in d.reason:
                lv = d.chosen_level
                m = d.active()[lv - 1]
                run.append(m)
                assert d.active()[lv] is not None
                low = h.layers[lv - 1]
                idx = int(np.flatnonzero(low.ids == m)[0])
                assert int(low.goals[idx]) not in h.states(s, lv)[lv - 1].at
            elif run:
                assert len(set(run)) == 1, run
                committed_runs += 1
                run = []
    # commitment keeps the strategy working on the corridor, and it did commit
    assert ok >= 0.9 * len(pairs), f"reached {ok}/{len(pairs)} with commitment"
    assert committed_runs >= 1


def test_a_target_node_no_module_aims_at_gets_a_fitted_module_that_finishes(built) -> None:
    """``fit_missing``: a target at a module's goal and at a node no module aims at (as a
    target's wide node may be): once at the module's goal, a module fitted then from the
    stored transitions for the missing node drives on to it."""
    import copy

    from controller.learning.contrib import State

    h, world, _ = built
    h = copy.deepcopy(h)
    L0 = h.layers[0]
    goals = set(int(g) for g in L0.goals)
    ga = int(L0.goals[0])
    off = next(
        n for n in (ga + 3, ga - 3, ga + 4, ga - 4) if 0 <= n < L0.n_states and n not in goals
    )
    target = State(np.array([ga, off]), np.array([0.5, 0.5]), tuple(sorted((ga, off))))
    assert TaskStrategy(h, target, max_level=0).fitted == {}  # off by default
    h.cfg.strategy.fit_missing = True
    strat = TaskStrategy(h, target, max_level=0)
    assert list(strat.fitted) == [off] and strat.fitted[off].goals.tolist() == [off]
    assert TaskStrategy(h, target, max_level=0).fitted[off] is strat.fitted[off]  # fitted once
    # from the module's goal, the fitted module drives to the missing node
    s, _ = world.reset(options={"node": ga})
    reasons = []
    for _ in range(200):
        d = strat.decide(s)
        reasons.append(d.reason)
        if off in s.at:
            break
        s, *_ = world.step(d.action)
    assert off in s.at, reasons[-3:]
    assert any("fitted module finishes" in r for r in reasons)
