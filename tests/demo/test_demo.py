"""``strata demo`` end to end, small: peers as processes on loopback, real PyBullet,
real MCAP logs read back. The report's numbers are recomputed here from the logs
(not through the report's own code) and compared."""

from __future__ import annotations

import contextlib
import io
import json
import re
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from controller.demo.pipeline import Budget, run_demo
from controller.demo.report import FIGURES
from controller.learning import load
from controller.mcaplog.reader import iter_decoded

pytestmark = pytest.mark.timeout(240)

#: tiny phases; a 5 x 5 grid per camera so a few seconds of motion make a layer
TINY = Budget(
    "tiny",
    [25.0, 15.0, 10.0],
    task_s=6.0,
    build_s=0.3,
    max_passes=1,
    learning={"bottom": {"grid_n": 5}},
    refine_s=[8.0],
)


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("demo")
    console = io.StringIO()  # what a user sees: the progress the demo writes to stderr
    with contextlib.redirect_stderr(console):
        res = run_demo(out, seed=3, budget=TINY, progress=True)
    return {
        "out": out,
        "res": res,
        "console": console.getvalue(),
        "report": json.loads((out / "report.json").read_text()),
        "run": json.loads((out / "run.json").read_text()),
    }


def _messages(path: Path, suffix: str) -> list[Any]:
    return [m.message for m in iter_decoded(path) if m.topic.endswith(suffix)]


def test_module_counts_in_the_report_are_those_the_logged_events_make(demo: dict[str, Any]) -> None:
    out, rep = demo["out"], demo["report"]
    counts: Counter[int] = Counter()
    for p in demo["run"]["phases"]:
        if p["name"].startswith("build"):  # a layer built again (build0r) starts from none
            built: Counter[int] = Counter()
            events = _messages(out / p["log"], "/learner/events")
            for e in events:
                built[e.layer] += {"add": 1, "delete": -1}.get(e.kind, 0)
            for lv in {e.layer for e in events if e.kind == "layer_built"}:
                counts[lv] = built[lv]
    from_log = [counts[lv] for lv in sorted(counts)]
    assert rep["modules_per_layer"] == from_log
    h = load(out / "hierarchy.npz")
    assert [L.n_modules for L in h.layers] == from_log
    assert rep["layers"] == len(h.layers) >= 1
    # the report's table says the same
    md = (out / "report.md").read_text()
    for lv, n in enumerate(from_log):
        assert f"| {lv} | {n} |" in md


def test_phase_ticks_are_the_clock_messages_logged(demo: dict[str, Any]) -> None:
    out = demo["out"]
    for p in demo["report"]["phases"]:
        if p["name"] == "targets":
            continue
        clocks = _messages(out / p["log"], "/clock")
        assert (
            len(clocks)
            == p["ticks"]
            == round(p["robot_s"] / demo["run"]["config"]["hal"]["period_s"])
        )


def test_task_numbers_come_from_the_task_log(demo: dict[str, Any]) -> None:
    out, t = demo["out"], demo["report"]["task"]
    log = out / "task.mcap"
    events = _messages(log, "/learner/events")
    placed = [json.loads(e.detail_json) for e in events if e.kind == "placed"]
    assert placed, "the learner placed the robot at the start through sim/place"
    assert t["start_tick"] == placed[0]["tick"]
    assert placed[0]["pose"] == pytest.approx(t["start_pose"], abs=1e-5)
    # the robot really stood at the start pose at that tick (ground truth)
    poses = {int(m.tick): m.robot for m in _messages(log, "/sim/pose")}
    r = poses[t["start_tick"]]
    assert (r.x, r.y) == pytest.approx(tuple(t["start_pose"][:2]), abs=0.02)
    reached = [e for e in events if e.kind == "reached"]
    assert t["reached"] == bool(reached)
    period = demo["run"]["config"]["hal"]["period_s"]
    if reached:
        assert t["time_s"] == pytest.approx((reached[0].tick - t["start_tick"]) * period)
    # the reached tick is the first one whose logged vision is at the target state
    from controller.task import Features, load_targets
    from controller.task import reached as at_target

    target = {x.name: x for x in load_targets(out / "targets.json")}["front"]
    hits = sorted(
        int(v.tick)
        for v in _messages(log, "/vision/goal")
        if v.tick >= t["start_tick"] and at_target(Features.from_message(v), target.features)
    )
    assert (hits[0] if hits else None) == (reached[0].tick if reached else None)
    # reached and held: the held tick ends the first unbroken run of hold_s within the
    # tolerance, in the logged vision; the report's end is the phase's last pose
    held = [e for e in events if e.kind == "held"]
    assert t["held"] == bool(held)
    hold_ticks = round(demo["run"]["config"]["task"]["hold_s"] / period)
    hit = set(hits)
    first_held = next((k for k in hits if all(k - j in hit for j in range(hold_ticks + 1))), None)
    assert first_held == (held[0].tick if held else None)
    last = max(poses)
    assert t["end_pose"] == pytest.approx([poses[last].x, poses[last].y, poses[last].yaw])
    assert t["end_s"] == pytest.approx((last - t["start_tick"]) * period)
    # chosen layer per step: the highest layer with an active module
    acts = [a for a in _messages(log, "/learner/activations") if a.mode.startswith("task:L")]
    assert len(acts) == t["steps"] > 0
    levels = [max((la.layer for la in a.layers if la.active_module >= 0), default=-1) for a in acts]
    assert max(levels) == t["max_level"]
    assert Counter(str(v) for v in levels) == Counter(
        {k: v for k, v in t["ticks_per_level"].items()}
    )
    for a in acts:  # every step carries every built layer's activations
        assert len(a.layers) == demo["report"]["layers"]


def test_lockstep_every_vision_tick_got_one_learner_command(demo: dict[str, Any]) -> None:
    log = demo["out"] / "task.mcap"
    vision = sorted(int(m.tick) for m in _messages(log, "/vision/goal"))
    cmds = Counter(
        int(m.tick)
        for m in _messages(log, "/wheels/command")
        if m.source.startswith(("task", "learner"))
    )
    assert vision and all(cmds[k] == 1 for k in vision)


def test_report_has_every_figure(demo: dict[str, Any]) -> None:
    for name in FIGURES:
        data = (demo["out"] / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name
    md = (demo["out"] / "report.md").read_text()
    assert "seed 3" in md and '"grid_n": 5' in md


def test_cli_rejects_an_unknown_budget(capsys: pytest.CaptureFixture[str]) -> None:
    from controller.commands import build_parser

    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["demo", "--budget", "huge"])
    assert exc.value.code == 2
    assert "invalid choice: 'huge'" in capsys.readouterr().err


def test_console_one_start_and_one_done_line_per_phase(demo: dict[str, Any]) -> None:
    lines = demo["console"].splitlines()
    phases = [p["name"] for p in demo["run"]["phases"]]
    assert phases[0] == "targets" and phases[-1] == "task"
    for name in phases:
        mine = [ln for ln in lines if ln.startswith(f"[{name}] ")]
        assert len(mine) == 2, (name, mine)
        assert mine[1].startswith(f"[{name}] done in ") and " s wall" in mine[1]
        start, end = lines.index(mine[0]), lines.index(mine[1])
        between = lines[start + 1 : end]
        if name.startswith("build"):
            level = int(name.removeprefix("build").removesuffix("r"))
            data = f"data{level}r.npz" if name.endswith("r") else f"data{level}.npz"
            assert mine[0] == f"[{name}] building layer {level} from {data}"
            # no tick bar and no rate: a build's work is before its first tick
            assert not any("ticks" in ln or "/s" in ln for ln in between), between
            assert f"    building layer {level} from " in between[0]
            assert any(f"layer {level} built in " in ln for ln in between)
            assert "modules per layer [" in mine[1]
        elif name != "targets":
            assert re.search(r", \d+ s \(\d+ ticks\)$", mine[0]), mine[0]
        # the learner's closing JSON summary is not echoed
        assert not any(ln.lstrip().startswith("{") for ln in between)


def test_console_states_the_planned_robot_time_once_and_it_is_what_ran(
    demo: dict[str, Any],
) -> None:
    console = demo["console"]
    assert console.count("planned: ") == 1
    assert f"planned: {TINY.plan()}\n" in console
    assert "robot time" in TINY.plan() and console.count("min of robot time") == 1
    n = demo["report"]["layers"]
    ran = sum(p["robot_s"] for p in demo["run"]["phases"])
    assert ran == pytest.approx(TINY.robot_s(n))
    assert (
        f"robot time run: {ran / 60:.1f} min, {n} layers "
        f"(the plan for {n} layers: {TINY.robot_s(n) / 60:.1f} min)" in console
    )


def test_help_gives_each_budgets_plan() -> None:
    from controller.commands import build_parser
    from controller.demo.pipeline import BUDGETS

    sub = next(a for a in build_parser()._actions if a.dest == "cmd")
    helptext = " ".join(sub.choices["demo"].format_help().split())
    for b in BUDGETS.values():
        assert " ".join(b.plan().split()) in helptext


def test_build_summaries_name_their_layer(demo: dict[str, Any]) -> None:
    for p in demo["run"]["phases"]:
        if not p["name"].startswith("build"):
            continue
        level = int(p["name"].removeprefix("build").removesuffix("r"))  # build0r: layer 0
        events = _messages(demo["out"] / p["log"], "/learner/events")
        built = [json.loads(e.detail_json) for e in events if e.kind == "layer_built"]
        end = [json.loads(e.detail_json) for e in events if e.kind == "phase_end"]
        assert [b["level"] for b in built] == [level]
        assert [e["level"] for e in end] == [level]


def test_task_log_holds_the_loaded_hierarchy_and_plots_its_goals(
    demo: dict[str, Any], tmp_path: Path
) -> None:
    from controller.mcaplog.plot import load_log, make_figures

    out = demo["out"]
    h = load(out / "hierarchy.npz")
    events = _messages(out / "task.mcap", "/learner/events")
    loaded = [json.loads(e.detail_json) for e in events if e.kind == "hierarchy_loaded"]
    assert [d["level"] for d in loaded] == list(range(len(h.layers)))
    for d, L in zip(loaded, h.layers, strict=True):
        assert d["path"] == str(out / "hierarchy.npz")
        assert d["ids"] == [int(x) for x in L.ids] and d["goals"] == [int(x) for x in L.goals]
    fig = make_figures(load_log(out / "task.mcap"))["goals"]
    title = fig.get_suptitle()
    assert f"({h.layers[0].n_modules} modules, loaded from {out / 'hierarchy.npz'})" in title
    drawn = [t.get_text() for ax in fig.axes[:2] for t in ax.texts]
    assert sorted(int(x) for x in drawn) == sorted(int(x) for x in h.layers[0].ids)
    assert all(len(ax.get_images()) == 1 for ax in fig.axes[:2])  # the task's frames behind


def test_the_bottom_layer_is_rebuilt_from_its_directed_pass_before_layer_1(
    demo: dict[str, Any],
) -> None:
    """``refine_s``: layer 0's modules run at random (``refine0``, commands tagged so), then
    layer 0 is rebuilt from the random and the directed data together (``build0r``)."""
    import numpy as np

    out = demo["out"]
    names = [p["name"] for p in demo["run"]["phases"]]
    assert names[1:5] == ["explore0", "build0", "refine0", "build0r"]
    with np.load(out / "data0.npz") as a, np.load(out / "data0r.npz") as b:
        n0, n_all = a["dt"].shape[0], b["dt"].shape[0]
        assert np.array_equal(a["dt"], b["dt"][:n0])  # the random data first, then the new
    assert n_all > n0
    sources = {m.source for m in _messages(out / "refine0.mcap", "/wheels/command")}
    assert sources == {"refine0"}
    assert demo["report"]["n_transitions"][0] == n_all  # layer 0 as rebuilt
