"""The task's goal-lost stop, driven in process on the toy world of the agents' tests,
and an upper exploration's events read back as its transitions."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from controller.config import learning_config, load_config
from controller.learning import Hierarchy, LearningConfig, bottom_state
from controller.learning.agents import LayerExplorer, TaskAgent, build_layer
from controller.learning.agents.explore import lower_layers, step_detail, step_from_detail
from controller.peers.learner_parts import GoalLostStop
from tests.peers.test_agents import PERIOD, Toy, _explore


@pytest.fixture(scope="module")
def lcfg() -> LearningConfig:
    return learning_config(load_config(seed=0))


@pytest.fixture(scope="module")
def h(lcfg: LearningConfig) -> Hierarchy:
    h = Hierarchy(lcfg)
    _, tr = _explore(h, lcfg, 9000).finish()
    build_layer(h, 0, tr, max_passes=2)
    return h


def _task(h: Hierarchy, lcfg: LearningConfig) -> TaskAgent:
    st = bottom_state({"wide": None, "omni": (0.3, 0.7)}, lcfg.bottom.cameras, lcfg.bottom.grid_n)
    assert st is not None
    agent = TaskAgent(h, lcfg.bottom, PERIOD, st, "spot", lambda v: False, 0.0625)
    agent.placed(0)
    return agent


def test_the_task_stops_for_good_once_the_goal_is_lost_longer_than_the_limit(h, lcfg) -> None:
    guard = GoalLostStop(_task(h, lcfg), 0.5, PERIOD)  # 0.5 s: 15 ticks
    toy, lost = Toy(), {"wide": None, "omni": None}
    for k in range(20):  # seen: the strategy drives
        st = guard.act(k, toy.views())
        assert st.source.startswith("task:L")
    for k in range(20, 35):  # lost for up to 14 ticks: still the strategy's
        assert guard.act(k, lost).source.startswith("task:L")
    assert guard.act(35, toy.views()).source.startswith("task:L")  # seen again: count anew
    sources, events = [], []
    for k in range(36, 60):
        st = guard.act(k, lost)
        sources.append(st.source)
        events += st.events
    # lost from tick 36: at tick 52, 16 ticks (0.53 s) > 0.5 s, the task stops
    assert sources.index("task:goal-lost") == 52 - 36
    assert all(s == "task:goal-lost" for s in sources[16:])
    (ev,) = [e for e in events if e.kind == "goal_lost"]
    assert ev.tick == 52 and ev.detail["timeout_s"] == 0.5
    after = guard.act(60, toy.views())  # the goal back does not restart a stopped task
    assert (after.left, after.right, after.source) == (0.0, 0.0, "task:goal-lost")
    figures, tr = guard.finish()
    assert tr is None and figures["goal_lost_tick"] == 52 and figures["start_tick"] == 0


def test_no_limit_never_stops(h, lcfg) -> None:
    guard = GoalLostStop(_task(h, lcfg), 0.0, PERIOD)
    lost = {"wide": None, "omni": None}
    assert all(guard.act(k, lost).source != "task:goal-lost" for k in range(300))


def test_an_upper_exploration_says_what_it_ran_over_and_each_transition(h, lcfg) -> None:
    agent, toy = LayerExplorer(h, lcfg.bottom, 1, PERIOD), Toy()
    events: list[Any] = []
    for k in range(900):
        st = agent.act(k, toy.views())
        toy.move(st)
        events += st.events
    start = [e for e in events if e.kind == "explore_start"]
    assert len(start) == 1 and start[0].tick == 0 and start[0].layer == 1
    assert start[0].detail == {"level": 1, "lower": lower_layers(h, 1)}
    steps = [step_from_detail(json.loads(json.dumps(e.detail))) for e in events[1:]]
    assert all(e.kind == "explore_step" for e in events[1:])
    _, tr = agent.finish()
    assert len(steps) == len(tr) > 0
    for mine, theirs in zip(steps, agent.explorer.items, strict=True):
        assert step_detail(mine) == step_detail(theirs)
        np.testing.assert_array_equal(mine[0].idx, theirs[0].idx)


def test_each_upper_exploration_run_draws_its_own_modules_with_its_seed(h, lcfg) -> None:
    def ran(seed: int | None) -> list[int]:
        agent, toy, out = LayerExplorer(h, lcfg.bottom, 1, PERIOD, seed), Toy(), []
        for k in range(600):
            st = agent.act(k, toy.views())
            toy.move(st)
            out.append(st.layers[0].active_module)
        return out

    default = ran(None)
    assert default == ran(h.cfg.seed + 1000)  # no seed: the hierarchy's, as before
    assert ran(11) != ran(12)
