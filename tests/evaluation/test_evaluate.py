"""strata evaluate on a tiny hierarchy learned here on the real simulator."""

from __future__ import annotations

import json
import logging
import re

import numpy as np
import pytest

from controller.commands import main
from controller.config import ConfigError, load_config
from controller.evaluation.evaluate import evaluate, write_outputs
from controller.evaluation.runner import EpisodeRunner, Job, flat_for
from controller.evaluation.stats import wilson
from controller.learning import Layer, load, save
from controller.training.simulator import learning_config, train_sim

# 240: the episodes now run on through the hold (2 s), and the fixture times out at 120 s
# under a load of 12 (measured); quiet, the module takes ~90 s
pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A hierarchy from ~45 s of random motion and ~30 s of upper exploration."""
    logging.getLogger("controller.learning.layer").setLevel(logging.ERROR)
    cfg = load_config(None, seed=3)
    lc = learning_config(cfg)
    lc.bottom_layer.fitted_max_iter = 60  # a rough fit is enough here and keeps the test short
    lc.upper_layer.fitted_max_iter = 60
    h, rep = train_sim(
        cfg, bottom_minutes=0.75, upper_minutes=0.5, lcfg=lc, max_passes=1, max_layers=2
    )
    path = tmp_path_factory.mktemp("h") / "tiny.npz"
    save(h, path)
    return cfg, path, rep


@pytest.fixture(scope="module")
def evaluated(tiny, tmp_path_factory):
    cfg, path, _ = tiny
    kw = dict(
        starts=2,
        targets=["front", "left", "side=1.5:0.6"],
        other_strategies=["layered", "bottom"],
        seed=5,
        max_s=4.0,
        min_distance_m=1.5,
    )
    serial = evaluate(cfg, path, workers=1, **kw)
    parallel = evaluate(cfg, path, workers=2, **kw)
    out = tmp_path_factory.mktemp("eval")
    write_outputs(serial, out)
    return serial, parallel, out


def test_train_sim_gives_a_loadable_hierarchy_with_its_data(tiny):
    _, path, rep = tiny
    h = load(path)
    assert h.layers[0].n_modules == rep.layers[0].modules >= 2
    assert len(h.data[0]) == rep.layers[0].transitions > 100
    # 45 s of motion at 30 Hz, cut at changes of the nearest node: fewer transitions than frames
    assert rep.layers[0].transitions < 0.75 * 60 * 30


def test_train_sim_refine_adds_directed_bottom_data_and_rebuilds_layer_0():
    """``refine_minutes``: after the random motion the built bottom layer's modules run
    (:class:`BottomRefiner`), and layer 0 is rebuilt from the random and the new data."""
    cfg = load_config(None, seed=3)
    lc = learning_config(cfg)
    lc.bottom_layer.fitted_max_iter = 30
    h0, r0 = train_sim(cfg, bottom_minutes=0.5, upper_minutes=0, lcfg=lc, max_passes=1)
    h, rep = train_sim(
        cfg, bottom_minutes=0.5, upper_minutes=0, lcfg=lc, max_passes=1, refine_minutes=[0.25]
    )
    assert len(rep.layers) == 1 and rep.layers[0].explore_s == pytest.approx(45.0)
    n0 = r0.layers[0].transitions
    assert len(h.data[0]) == rep.layers[0].transitions > n0  # the random data, then more
    assert np.array_equal(h.data[0].dt[:n0], h0.data[0].dt)
    assert h.layers[0].n_modules == rep.layers[0].modules >= 1


def test_json_and_table_agree_with_the_per_start_results(evaluated):
    serial, _, out = evaluated
    doc = json.loads((out / "evaluation.json").read_text())
    assert [(r["target"], r["strategy"]) for r in doc["runs"]] == [
        ("front", "layered"),
        ("front", "bottom"),
        ("front", "flat"),
        ("left", "layered"),
        ("left", "bottom"),
        ("side=1.5:0.6", "layered"),
        ("side=1.5:0.6", "bottom"),
    ]
    # the spec target was recorded where it says: 1.5 m in front of the goal, 0.6 m to its left
    gx, gy = doc["world"]["goal_xy"]
    x, y, yaw = doc["targets"]["side=1.5:0.6"]["pose"]
    assert (x, y) == pytest.approx((gx - 1.5, gy + 0.6))
    assert yaw == pytest.approx(np.arctan2(gy - y, gx - x))
    for t, nodes in doc["target_nodes"].items():
        assert nodes["flat_goal"] in nodes["nodes"], t
        counts = nodes["transitions_ending_at"]
        assert counts[str(nodes["flat_goal"])] == max(counts.values()), t
        assert len(nodes["candidate_goals"]) == len(doc["hierarchy"]["module_counts"])
    # visited: transitions ending with the target's nodes together, counted here afresh
    data = load(doc["hierarchy"]["path"]).data[0]
    table = (out / "evaluation.md").read_text()
    for t, nodes in doc["target_nodes"].items():
        pairs = [sorted(int(x) for x in row if x >= 0) for row in data.s2_at]
        assert nodes["visited_transitions"] == pairs.count(sorted(nodes["nodes"])), t
        assert (f"**Not visited:** target {t!r}" in table) == (nodes["visited_transitions"] == 0)
        if nodes["visited_transitions"] == 0:
            near = nodes.get("nearest_visited")
            if near is None:  # no visited state sees the goal in as many cameras
                assert all(len(p) != len(nodes["nodes"]) for p in pairs), t
            else:
                assert pairs.count(sorted(near["nodes"])) == near["transitions"] > 0
    for run in doc["runs"]:
        assert len(run["results"]) == 2
        ok = [r for r in run["results"] if r["success"]]
        assert run["successes"] == len(ok)
        assert run["success_rate"] == pytest.approx(len(ok) / 2)
        # the same starts for every strategy
        assert [r["start"] for r in run["results"]] == doc["starts_poses"]
        # the one-tick figure beside the held one: every held episode had reached
        assert run["reached"] == sum(r["reached"] for r in run["results"]) >= run["successes"]
        assert run["reached_ci95"] == pytest.approx(list(wilson(run["reached"], 2)))
        for r in run["results"]:
            assert r["success"] or r["time_s"] == pytest.approx(4.0, abs=0.04)
            if r["success"]:  # held 2 s (the config's task.hold_s) after the first reach
                assert r["reached"] and r["held_s"] == pytest.approx(2.0)
                assert r["time_s"] >= r["reach_time_s"] + 2.0 - 1e-6  # (a break restarts it)
            # who drove, tick by tick, to the episode's end (the hold included)
            sp = r["level_spans"]
            assert sp[0][0] == 0.0 and sp[-1][1] == pytest.approx(r["time_s"], abs=0.04)
            assert all(a[1] == pytest.approx(b[0]) for a, b in zip(sp, sp[1:], strict=False))
            hold = sum(b - a for a, b, lv in sp if lv == -2)
            assert hold == pytest.approx(r["hold_ticks"] * doc["settings"]["period_s"], abs=1e-3)
            assert r["reached"] or r["hold_ticks"] == 0  # the hold law only after a reach
            assert np.isfinite(r["end_goal_distance_m"]) and r["target_goal_distance_m"] > 0
            d = np.hypot(
                r["start"][0] - doc["world"]["goal_xy"][0],
                r["start"][1] - doc["world"]["goal_xy"][1],
            )
            assert r["distance_m"] == pytest.approx(d) and d >= 1.5
        label = {
            "layered": "layered",
            "bottom": "bottom layer only",
            "flat": "flat Q \\(this target\\)",
        }
        m = re.search(
            rf"\| {run['target']} \| {label[run['strategy']]} \| (\d+)/(\d+) \| (\d+) % "
            rf"\((\d+)-(\d+)\) \|",
            table,
        )
        assert m, table
        assert (int(m[1]), int(m[2])) == (len(ok), 2)
        assert int(m[3]) == round(100 * len(ok) / 2)
        # every rate with its Wilson 95 % interval, in the table and the JSON
        lo, hi = wilson(len(ok), 2)
        assert (int(m[4]), int(m[5])) == (round(100 * lo), round(100 * hi))
        assert run["success_ci95"] == pytest.approx([lo, hi])
    for t in (
        "front",
        "left",
        "side=1.5:0.6",
    ):  # the start-by-start table: targets with both strategies
        assert re.search(rf"^\| {re.escape(t)} \| \d+ \| \d+ \| \d+ \| \d+ \|", table, re.M), table
    assert "one tick (Wilson 95 %)" in table and "control per layer" in table
    for name in (
        "eval_success.png",
        "eval_paths.png",
        "eval_layers.png",
        "eval_times.png",
        "eval_distance.png",
    ):
        assert (out / name).stat().st_size > 1000


def test_paired_compares_layered_and_bottom_start_by_start():
    from controller.evaluation.report import paired

    def run(target, strategy, results):
        return {
            "target": target,
            "strategy": strategy,
            "results": [{"success": ok, "time_s": t} for ok, t in results],
        }

    doc = {
        "runs": [
            run("a", "layered", [(True, 5.0), (True, 7.0), (True, 3.0), (False, 9.0), (True, 2.0)]),
            run("a", "bottom", [(True, 6.0), (True, 6.0), (True, 3.0), (True, 4.0), (False, 9.0)]),
            run("b", "layered", [(True, 1.0)]),
            run("c", "flat", [(True, 1.0)]),
        ]
    }
    assert paired(doc) == {
        "a": {
            "both": 3,
            "faster": 1,
            "slower": 1,
            "same": 1,
            "mean_diff_s": 0.0,
            "only_layered": 1,
            "only_bottom": 1,
        }
    }


def test_same_seed_same_json_serial_or_two_workers(evaluated):
    serial, parallel, _ = evaluated
    a, b = dict(serial), dict(parallel)
    for d in (a, b):
        d.pop("timing")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_bottom_only_never_activates_an_upper_layer(evaluated, tiny):
    serial, _, _ = evaluated
    h = load(tiny[1])
    bottom = next(r for r in serial["runs"] if r["strategy"] == "bottom")
    for res in bottom["results"]:
        assert res["max_level"] == 0
        assert sum(res["level_ticks"][1:]) == 0 and res["level_ticks"][0] > 0
    assert len(h.layers) >= 2  # there was a layer it could have used


def test_flat_learns_from_the_bottom_layers_transitions(tiny):
    _, path, _ = tiny
    h = load(path)
    tr = h.data[0]
    # a target the tiny exploration did reach (45 s of motion rarely passes "front"):
    # the end state of a transition at the most visited node
    nodes, counts = np.unique(tr.s2_at[tr.s2_at >= 0], return_counts=True)
    n = int(np.flatnonzero((tr.s2_at == nodes[np.argmax(counts)]).any(axis=1))[0])
    ts = tr.state(n, "s2")
    flat = flat_for(h, ts)
    assert flat.layer.Q.max() > 0
    # its goal: the target's node that most transitions end at
    reached = {n: int((tr.s2_at == n).any(axis=1).sum()) for n in ts.at}
    assert reached[flat.goal] == max(reached.values()) > 0
    ref = Layer(h.n_bottom_states, h.n_bottom_actions, h.cfg.layer(0), 0)
    ref.add_module(flat.goal)
    ref.fit(tr)
    np.testing.assert_allclose(flat.layer.Q, ref.Q)
    half = Layer(h.n_bottom_states, h.n_bottom_actions, h.cfg.layer(0), 0)
    half.add_module(flat.goal)
    half.fit(tr.subset(slice(0, len(tr) // 2)))
    assert not np.allclose(half.Q, flat.layer.Q)  # the data matters: the check above can fail


def test_an_episode_started_at_the_target_is_reached_at_once_and_held(tiny):
    cfg, path, _ = tiny
    with EpisodeRunner(cfg, path, max_s=2.0, hold_s=0.0) as runner:
        pose = runner.target("left").pose
        for strategy in ("layered", "bottom", "flat"):
            rec = runner.run(Job("left", strategy, 0, pose))
            assert rec.success and rec.ticks == 0 and rec.time_s == 0.0  # the one-tick test
    with EpisodeRunner(cfg, path, max_s=4.0) as runner:  # the config's hold, 2 s
        rec = runner.run(Job("left", "layered", 0, pose))
        assert rec.reached and rec.reach_time_s == 0.0
        # the hold law keeps it there: 60 ticks within the tolerance, then the episode ends
        assert rec.success and rec.ticks == 60 and rec.held_s == pytest.approx(2.0)
        assert rec.hold_ticks == 60 and rec.level_spans == [[0.0, 2.0, -2]]
        assert rec.end_target_distance_m < 0.1


def test_the_hold_judge_wants_an_unbroken_span():
    from controller.hold import HoldJudge

    j = HoldJudge(3)
    verdicts = [False, True, True, False, True, True, True, True]
    done = [j.update(k, v) for k, v in enumerate(verdicts)]
    assert j.first_reach == 1 and j.runs == 2
    assert done == [False] * 7 + [True] and j.held_tick == 7 and j.best_ticks == 3
    assert HoldJudge(0).update(5, True)  # hold 0: the one-tick test


def test_cli_bad_hierarchy_file_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "h.npz"
    bad.write_bytes(b"not a zip")
    assert (
        main(["evaluate", "--hierarchy", str(bad), "--starts", "1", "--out", str(tmp_path / "o")])
        == 2
    )
    assert "not a readable hierarchy file" in capsys.readouterr().err
    assert main(["evaluate", "--hierarchy", str(bad), "--targets", "moon"]) == 2
    assert "unknown target" in capsys.readouterr().err
    for spec in (
        "side=0.7",
        "side=x:0",
        "side=-1:0",
        "=1:0",
        "side=1:0:0:0",
        "side=nan:0",
        "front=1:0",
    ):
        assert main(["evaluate", "--hierarchy", str(bad), "--targets", spec]) == 2
        assert "bad target spec" in capsys.readouterr().err, spec
    assert main(["evaluate", "--hierarchy", str(bad), "--targets", "a=1:0,a=2:0"]) == 2
    assert "used twice" in capsys.readouterr().err
    assert main(["evaluate", "--hierarchy", str(bad), "--other-strategies", "greedy"]) == 2
    assert "--other-strategies: unknown strategy 'greedy'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # argparse's own usage error
        main(["evaluate", "--hierarchy", str(bad), "--hold-s", "-1"])
    assert exc.value.code == 2 and "a duration >= 0" in capsys.readouterr().err


def test_a_hold_as_long_as_the_episode_is_a_clear_error(tiny, capsys):
    cfg, path, _ = tiny
    with pytest.raises(ConfigError, match=r"--hold-s must be in \[0, --max-s 5\)"):
        evaluate(cfg, path, starts=1, targets=["front"], max_s=5.0, hold_s=5.0)
    assert main(["evaluate", "--hierarchy", str(path), "--max-s", "1", "--out", "x"]) == 2
    assert "--hold-s must be in [0, --max-s 1) s, got 2.0" in capsys.readouterr().err


def test_a_target_outside_the_field_is_a_clear_error(tiny):
    from hal.errors import ConfigError

    cfg, path, _ = tiny
    with pytest.raises(ConfigError, match="not inside the"):
        evaluate(cfg, path, starts=1, targets=["wall=1:5"], max_s=1.0)


def test_refit_runs_each_variant_on_the_stored_experience(tiny, evaluated, capsys):
    from bench.refit import main as refit_main
    from bench.refit import parse_variant, refit

    cfg, path, _ = tiny
    serial = evaluated[0]
    h = load(path)
    n = len(h.data[0])
    variants = [
        parse_variant(""),
        parse_variant(f"first={n // 2}"),
        parse_variant(" gamma = 0.9, discount_per=step"),
    ]
    # the evaluation's flat run on front: same starts, seed, limits
    res = refit(
        cfg,
        path,
        variants,
        starts=2,
        seed=5,
        target="front",
        max_s=4.0,
        min_distance_m=1.5,
        show=False,
    )
    rows = res["variants"]
    flat = next(r for r in serial["runs"] if r["target"] == "front" and r["strategy"] == "flat")
    # as saved, the refit is the evaluation's flat baseline, episode for episode
    assert [(x["success"], x["time_s"], x["ticks"]) for x in rows[0]["results"]] == [
        (e["success"], e["time_s"], e["ticks"]) for e in flat["results"]
    ]
    assert rows[0]["successes"] == flat["successes"]
    # first=N learns from the first N transitions: their count and their robot time
    assert [r["transitions"] for r in rows] == [n, n // 2, n]
    assert rows[1]["robot_s"] == pytest.approx(float(h.data[0].dt[: n // 2].sum()))
    assert (rows[2]["settings"]["gamma"], rows[2]["settings"]["discount_per"]) == (0.9, "step")
    assert rows[2]["settings"]["theta_add"] == h.cfg.layer(0).theta_add  # the others as saved
    for r in rows:  # (45 s of motion may never reach front's node: then no node has a value)
        assert r["nodes"] == 0 or 0.0 < r["v_min"] <= r["v_median"] <= r["v_max"] <= 1.0
    # bad variants are refused before anything runs, saying what is known
    with pytest.raises(ConfigError, match="unknown setting learning.bottom_layer.gama"):
        refit(
            cfg, path, [{}, parse_variant("gama=0.9")], starts=1, seed=5, target="left", max_s=1.0
        )
    with pytest.raises(ConfigError, match=r"first must be in \[1, "):
        refit(
            cfg, path, [parse_variant(f"first={n + 1}")], starts=1, seed=5, target="left", max_s=1.0
        )
    for bad, msg in (
        ("first=half", "first must be a whole number"),
        ("gamma=0.9,gamma=0.8", "given twice"),
        ("gamma", "expected KEY=VALUE"),
    ):
        with pytest.raises(ConfigError, match=msg):
            parse_variant(bad)
    assert (
        refit_main(
            [
                "--hierarchy",
                str(path),
                "--starts",
                "1",
                "--max-s",
                "1",
                "--target",
                "left",
                "-q",
                "--variant",
                "gamma=2",
            ]
        )
        == 2
    )
    assert "gamma must be in" in capsys.readouterr().err
    out = path.parent / "refit.json"
    assert (
        refit_main(
            [
                "--hierarchy",
                str(path),
                "--starts",
                "1",
                "--seed",
                "5",
                "--max-s",
                "1",
                "--min-distance",
                "1.5",
                "--target",
                "left",
                "-q",
                "--variant",
                "",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert "SMDP steps of at most 2 ticks: as saved " in printed
    assert (
        "max_a Q over omni nodes" in printed and f"{doc['variants'][0]['successes']}/1" in printed
    )
    assert doc["variants"][0]["transitions"] == n and doc["seed"] == 5


def test_value_shape_counts_the_omni_nodes_transitions_start_from():
    from bench.refit import value_shape
    from controller.learning import FlatQ
    from controller.learning.contrib import State
    from controller.learning.transitions import Transitions

    flat = FlatQ(State.one_hot(95), 162, 9)
    Q = flat.layer.Q[0]
    Q[90, 2] = 0.5  # a turn on the spot (-1, 1) is best
    Q[91, 8] = 0.3  # full forward is best
    Q[95, :] = 0.9  # the goal: left out
    Q[93, 8] = 0.8  # valued, but no transition starts there: left out
    a = (np.array([8]), np.array([1.0]))
    tr = Transitions.from_list(
        [(State.one_hot(i), a, State.one_hot(95), 0.1) for i in (90, 91, 92, 95, 10)]
    )
    shape = value_shape(flat, tr, range(81, 162))  # 92 has no value, 10 is the wide camera's
    assert shape == {
        "nodes": 2,
        "v_min": 0.3,
        "v_median": pytest.approx(0.4),
        "v_max": 0.5,
        "spin_share": 0.5,
    }


def test_visits_and_node_steps_tell_the_nearest_visited_state():
    from controller.evaluation.report import unvisited_line
    from controller.learning.contrib import State, node_steps
    from controller.learning.transitions import Transitions

    a = (np.array([0]), np.array([1.0]))

    def st(*at):
        return State(np.array(at), np.full(len(at), 1.0 / len(at)), tuple(at))

    tr = Transitions.from_list([(st(1), a, st(10, 90), 0.1)] * 3 + [(st(1), a, st(12), 0.1)])
    assert tr.visits() == {(10, 90): 3, (12,): 1}
    # wide 10 = row 1 col 1, omni 90 = local 9 = row 1 col 0; wide 12 = row 1 col 3
    assert node_steps((10, 90), (12, 90)) == 2.0
    assert node_steps((10, 90), (10, 100)) == pytest.approx(np.hypot(1, 1))
    assert node_steps((10, 90), (12,)) == float("inf")  # not the same cameras
    info = {
        "nodes": [12, 90],
        "visited_transitions": 0,
        "nearest_visited": {"nodes": [10, 90], "transitions": 3, "steps": 2.0},
    }
    line = unvisited_line("x", info)
    assert "never visited" in line and "[10, 90] (3 transitions" in line and "2 grid steps" in line
    assert unvisited_line("x", {**info, "visited_transitions": 1}) is None
