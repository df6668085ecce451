"""The learner's agents in process, on a toy world: the goal seen by the omni camera
moves with the wheel torques (u with the turn, v with the forward torque), so the
bottom layer's states and modules are real, only the physics is not."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from controller.config import learning_config, load_config
from controller.learning import (
    Hierarchy,
    LearningConfig,
    LearningError,
    bottom_state,
    bottom_transitions,
)
from controller.learning.agents import (
    BottomRefiner,
    Idle,
    LayerExplorer,
    RandomExplorer,
    RandomHold,
    Step,
    TaskAgent,
    build_layer,
)
from controller.learning.contrib import REP_TORQUES, State
from controller.learning.layer import Layer
from controller.learning.transition_store import load_transitions, save_transitions
from controller.run import PACKAGE_ROOT
from hal.errors import ConfigError

PERIOD = 1 / 30


class Toy:
    """The goal's omni centroid, moved by each step's torques; None outside [0, 1]."""

    def __init__(self) -> None:
        self.u, self.v = 0.5, 0.5

    def views(self) -> dict[str, Any]:
        return {"wide": None, "omni": (self.u, self.v)}

    def move(self, st: Step) -> None:
        self.u = min(0.95, max(0.05, self.u + 0.01 * (st.left - st.right)))
        self.v = min(0.95, max(0.05, self.v + 0.01 * (st.left + st.right)))


def _explore(h: Hierarchy, lcfg: LearningConfig, ticks: int, seed: int = 0) -> RandomExplorer:
    agent = RandomExplorer(h, lcfg.bottom, RandomHold(seed, PERIOD, 0.3, 3.0), PERIOD)
    toy = Toy()
    for k in range(ticks):
        toy.move(agent.act(k, toy.views()))
    return agent


@pytest.fixture(scope="module")
def lcfg() -> LearningConfig:
    return learning_config(load_config(seed=0))


@pytest.fixture(scope="module")
def built(lcfg: LearningConfig) -> tuple[Hierarchy, Any]:
    """A hierarchy whose bottom layer was built from 5 minutes of random motion."""
    h = Hierarchy(lcfg)
    _, tr = _explore(h, lcfg, 9000).finish()
    return h, build_layer(h, 0, tr, max_passes=2)


def test_random_explorer_holds_seeded_torques_and_keeps_its_frames(lcfg) -> None:
    h = Hierarchy(lcfg)
    agent = _explore(h, lcfg, 300, seed=4)
    ref = RandomHold(4, PERIOD, 0.3, 3.0)
    assert [f.torques for f in agent.frames] == [ref.act(k) for k in range(300)]
    assert len({f.torques for f in agent.frames}) > 1  # holds end, new torques come
    st = agent.act(300, {"wide": None, "omni": None})
    assert st.source == "explore0" and st.layers == []  # nothing built yet: no records
    figures, tr = agent.finish()
    assert figures == {"frames": 301, "transitions": len(tr), "visible": 300}
    again = bottom_transitions(agent.frames, lcfg.bottom)  # the one cut, nothing else
    assert all(np.array_equal(getattr(tr, f), getattr(again, f)) for f in tr.FIELDS)
    assert len(tr) > 0


def test_random_hold_on_the_grid_draws_only_the_nine_representative_actions() -> None:
    grid = RandomHold(4, PERIOD, 0.3, 3.0, torques="grid")
    acts = [grid.act(k) for k in range(3000)]
    assert set(acts) <= {(float(a), float(b)) for a in (-1, 0, 1) for b in (-1, 0, 1)}
    assert len(set(acts)) == 9  # every one of them, in 3000 ticks of 0.3-3 s holds
    uniform = [RandomHold(4, PERIOD, 0.3, 3.0).act(k) for k in range(300)]
    assert len(set(uniform) & set(acts)) == 0  # the default draws off the grid
    with pytest.raises(ValueError, match="torques"):
        RandomHold(4, PERIOD, 0.3, 3.0, torques="normal")
    wander = RandomHold(4, PERIOD, 0.3, 3.0, torques="wander")
    holds = set(wander.act(k) for k in range(20000))
    on = [(a, b) for a, b in holds if a > 0 and b > 0 and abs(a - b) <= 0.5]
    spots = [(a, b) for a, b in holds if a == -b]
    back = [(a, b) for a, b in holds if a < 0 and b < 0]
    assert len(on) > 0.55 * len(holds) and spots and back  # mostly driving on, never stuck


def test_build_reports_every_change_then_a_summary(built) -> None:
    h, b = built
    kinds = [e.kind for e in b.events]
    assert kinds[-1] == "layer_built" and "add" in kinds
    summary = b.events[-1].detail
    assert summary["n_modules"] == h.layers[0].n_modules == b.report.n_modules >= 2
    assert summary["ids"] == [int(x) for x in h.layers[0].ids]
    assert all(e.tick == 0 for e in b.events)
    json.dumps([e.detail for e in b.events], default=float)  # each becomes an event's JSON
    times = summary["count_times_s"]
    assert times == sorted(times) and times[-1] <= summary["data_s"] * summary["passes"] + 1e-6


def test_layer_explorer_runs_lower_modules_and_gathers_upper_transitions(built, lcfg) -> None:
    h, _ = built
    with pytest.raises(LearningError, match="needs layers 0..1"):
        LayerExplorer(h, lcfg.bottom, 2, PERIOD)
    agent, toy = LayerExplorer(h, lcfg.bottom, 1, PERIOD), Toy()
    active = []
    for k in range(600):
        st = agent.act(k, toy.views())
        toy.move(st)
        eps = 1e-9  # a blend of torque levels may round past +-1; the drive clamps
        assert st.source == "explore1" and abs(st.left) <= 1 + eps and abs(st.right) <= 1 + eps
        assert len(st.layers) == 1 and len(st.layers[0].goal_activation) == h.layers[0].n_modules
        active.append(st.layers[0].active_module)
    ran = {m for m in active if m >= 0}
    assert ran and ran <= {int(i) for i in h.layers[0].ids}  # module ids, not indices
    figures, tr = agent.finish()
    assert figures["transitions"] == len(tr) > 0
    assert sum(figures["outcomes"].values()) >= len(tr)


def test_bottom_refiner_holds_one_action_per_node_tries_the_untried_and_adds_to_the_data(
    built, lcfg
) -> None:
    h, _ = built
    with pytest.raises(LearningError, match="layer 0 built"):
        BottomRefiner(Hierarchy(lcfg), lcfg.bottom, PERIOD)
    agent, toy = BottomRefiner(h, lcfg.bottom, PERIOD, seed=3), Toy()
    before = agent.counts.copy()
    assert before.sum() == len(h.data[0])  # every stored transition counted once
    reps = {tuple(r) for r in REP_TORQUES.tolist()}
    runs: list[int] = []
    last = None
    for k in range(900):
        st = agent.act(k, toy.views())
        toy.move(st)
        assert st.source == "refine0"
        assert (st.left, st.right) in reps  # one representative action, not a blend
        if (st.left, st.right) == last:
            runs[-1] += 1
        else:
            runs.append(1)
        last = (st.left, st.right)
    # held for at least hold_min_s (0.3 s: 9 ticks) each, whatever the nodes do (a run
    # may be longer: the same action drawn twice)
    assert min(runs[:-1]) >= 9 and max(runs) > 30
    assert agent.counts.sum() > before.sum()  # its choices are counted
    figures, tr = agent.finish()
    assert tr is not None and figures["transitions_before"] == len(h.data[0])
    assert len(tr) == len(h.data[0]) + figures["transitions"] and figures["transitions"] > 0
    assert figures["frames"] == 900 and sum(figures["outcomes"].values()) > 0
    # the bonus: at a node whose actions' Q are equal, the least-tried action is chosen
    node = int(np.flatnonzero(agent.counts.sum(axis=1) > 0)[0])
    flat = BottomRefiner(h, lcfg.bottom, PERIOD, seed=3, bonus=1.0)
    flat.h = Hierarchy(lcfg)
    flat.h.layers = [Layer(h.n_bottom_states, h.n_bottom_actions, lcfg.layer(0))]
    flat.h.layers[0].add_module(0)
    flat.counts[node] = 5.0
    flat.counts[node, 7] = 0.0
    assert flat._choose(0, State(np.array([node]), np.array([1.0]), (node,))) == 7
    assert flat.counts[node, 7] == 1.0


def test_task_waits_for_its_start_runs_the_strategy_and_coasts_once_reached(built, lcfg) -> None:
    h, _ = built
    target = Toy()
    target.u, target.v = 0.3, 0.7
    st0 = bottom_state(target.views(), lcfg.bottom.cameras, lcfg.bottom.grid_n)
    judged: list[Any] = []

    def judge(views: dict[str, Any]) -> bool:
        judged.append(views)
        return len(judged) == 40  # "reached" on the 40th judged tick only

    agent = TaskAgent(h, lcfg.bottom, PERIOD, st0, "spot", judge, 0.0625)
    assert set(agent.start_detail()) == {"candidates", "candidate_ids", "target_g", "theta_q"}
    toy = Toy()
    st = agent.act(0, toy.views())
    assert (st.left, st.right, st.source) == (0.0, 0.0, "task:placing")
    agent.placed(5)
    assert agent.act(4, toy.views()).source == "task:placing"  # before the start tick
    events = []
    for k in range(5, 100):
        st = agent.act(k, toy.views())
        toy.move(st)
        events += st.events
        if st.source == "task:hold":
            break
        assert st.source.startswith("task:L")
        # the bottom layer's record names the module the strategy aims at there
        assert st.layers[0].target_module == int(h.layers[0].ids[agent.strategy.candidates[0]])
    reached = [e for e in events if e.kind == "reached"]
    assert len(reached) == 1 and reached[0].tick == 44
    assert reached[0].detail == {"tick": 44, "time_s": 39 * PERIOD, "target": "spot", "tol": 0.0625}
    # hold_ticks 0: held on the reach itself (the old one-tick test)
    assert [e.tick for e in events if e.kind == "held"] == [44]
    after = agent.act(45, toy.views())  # no hold law: zero torques (coast)
    assert (after.left, after.right, after.source) == (0.0, 0.0, "task:hold")
    assert len(judged) == 41  # still judged after the reach (the hold is judged too)
    figures, tr = agent.finish()
    assert tr is None and figures["start_tick"] == 5 and figures["reached_tick"] == 44
    assert figures["held_tick"] == 44 and figures["hold_breaks"] == 1


def test_task_holds_with_its_law_and_judges_an_unbroken_hold(built, lcfg) -> None:
    h, _ = built
    st0 = bottom_state(Toy().views(), lcfg.bottom.cameras, lcfg.bottom.grid_n)
    verdicts = iter([False, True, True, False, True, True, True, True, True] + [True] * 20)
    laws: list[Any] = []

    def law(views: dict[str, Any]) -> tuple[float, float] | None:
        laws.append(views)
        return None if len(laws) == 1 else (0.1, -0.1)  # first: the strategy drives

    agent = TaskAgent(
        h, lcfg.bottom, PERIOD, st0, "spot", lambda v: next(verdicts), 0.0625,
        hold=law, hold_ticks=4,
    )  # fmt: skip
    agent.placed(0)
    steps = [agent.act(k, Toy().views()) for k in range(9)]
    sources = [s.source for s in steps]
    assert sources[0].startswith("task:L")  # before the reach: the strategy
    assert sources[1].startswith("task:L")  # the law said None: the strategy re-approaches
    assert sources[2:] == ["task:hold"] * 7 and (steps[2].left, steps[2].right) == (0.1, -0.1)
    kinds = [(e.kind, e.tick) for s in steps for e in s.events if e.kind in ("reached", "held")]
    # in tolerance at 1-2, out at 3, back from 4: held once 4..8 spans 4 ticks
    assert kinds == [("reached", 1), ("held", 8)]
    held = next(e for s in steps for e in s.events if e.kind == "held")
    assert held.detail["breaks"] == 1 and held.detail["reached_s"] == PERIOD
    assert agent.finish()[0]["best_held_s"] == 4 * PERIOD


def test_idle_reports_activations_and_never_moves(built, lcfg) -> None:
    h, _ = built
    st = Idle(h, lcfg.bottom, "build").act(3, Toy().views())
    assert (st.left, st.right, st.source) == (0.0, 0.0, "build")
    assert max(st.layers[0].goal_activation) > 0  # the toy's centre is a known state


def test_transitions_round_trip_and_a_bad_file_is_a_config_error(lcfg, tmp_path: Path) -> None:
    _, tr = _explore(Hierarchy(lcfg), lcfg, 600).finish()
    p = save_transitions(tr, tmp_path / "d.npz")
    back = load_transitions(p)
    assert all(np.array_equal(getattr(tr, f), getattr(back, f)) for f in tr.FIELDS)
    assert not list(tmp_path.glob("*.tmp*"))  # written via a rename
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match="bad.npz"):
        load_transitions(tmp_path / "bad.npz")
    with pytest.raises(ConfigError, match="missing.npz"):
        load_transitions(tmp_path / "missing.npz")


def test_the_agents_import_no_middleware_simulator_or_vision() -> None:
    code = (
        "import sys, controller.learning.agents, controller.learning.transition_store; "
        "print([m for m in ('zenoh', 'pybullet', 'cv2') if m in sys.modules])"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=PACKAGE_ROOT, check=True
    )
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
