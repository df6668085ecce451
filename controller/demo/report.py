"""The demo's report: numbers recomputed from the MCAP logs, figures, ``report.md``.

Everything in ``report.json`` comes from the logs a demo run wrote (the learner's
``learner/events`` and ``learner/activations``, the simulator's ``sim/pose``) and from
``run.json`` (phases, wall times, parameters); :func:`summarize` is what a test calls
to check that. Figures (PNG, matplotlib's Agg backend):

- ``demo_hierarchy.png``: layers and their modules, each upper module linked to the
  lower module that is its goal (paper fig. 6);
- ``demo_bottom_goals.png``: the bottom modules' goals on each camera's image plane
  (figs. 7, 8);
- ``demo_counts.png``: module count per layer as self-distribution swept the
  exploration data;
- ``demo_activations.png``: during the task, every module's goal activation per layer
  over time, the active module marked (figs. 9-11);
- ``demo_climb.png``: which layer's candidate was chosen, and which module of each
  layer was active, when (fig. 12);
- ``demo_path.png``: the robot's path on the field during the task.

The figures are drawn by :mod:`controller.demo.figures`. A little over 400 lines: reading
the logs, the summary and its markdown stay together, since every number in
``report.md`` is one of ``report.json``'s.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from controller.demo.figures import (
    fig_activations,
    fig_bottom_goals,
    fig_climb,
    fig_counts,
    fig_hierarchy,
    fig_path,
)
from controller.demo.goals_figure import task_frames
from controller.field import field_geometry
from controller.mcaplog.plot import bottom_config
from controller.mcaplog.reader import iter_decoded

log = logging.getLogger(__name__)

FIGURES = (
    "demo_hierarchy.png",
    "demo_bottom_goals.png",
    "demo_counts.png",
    "demo_activations.png",
    "demo_climb.png",
    "demo_path.png",
)


# -- reading the logs ---------------------------------------------------------------------
def read_events(path: str | Path) -> list[dict[str, Any]]:
    """Every ``learner/events`` message of a log, in order, with its detail parsed."""
    p = Path(path)
    out = []
    for m in iter_decoded(p, topics=_topics(p, ("/learner/events",))):
        e = m.message
        out.append(
            {
                "tick": int(e.tick),
                "kind": e.kind,
                "layer": int(e.layer),
                "module": int(e.module),
                "state": int(e.state),
                "detail": json.loads(e.detail_json or "{}"),
            }
        )
    return out


def _channels(path: Path) -> list[str]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summ = make_reader(f).get_summary()
        return [c.topic for c in summ.channels.values()] if summ else []


def _topics(path: Path, suffixes: tuple[str, ...]) -> list[str]:
    return [t for t in _channels(path) if t.endswith(suffixes)]


def read_task(path: str | Path) -> dict[str, Any]:
    """The task run: per tick the chosen layer, each layer's activations and active module, the path."""
    p = Path(path)
    want = _topics(p, ("/learner/activations", "/learner/events", "/sim/pose"))
    acts: list[Any] = []
    events: list[dict[str, Any]] = []
    poses: dict[int, tuple[float, float, float]] = {}
    for m in iter_decoded(p, topics=want):
        if m.topic.endswith("/learner/activations"):
            acts.append(m.message)
        elif m.topic.endswith("/learner/events"):
            e = m.message
            events.append(
                {
                    "tick": int(e.tick),
                    "kind": e.kind,
                    "layer": int(e.layer),
                    "module": int(e.module),
                    "state": int(e.state),
                    "detail": json.loads(e.detail_json or "{}"),
                }
            )
        else:
            r = m.message.robot
            poses[int(m.message.tick)] = (float(r.x), float(r.y), float(r.yaw))
    acts.sort(key=lambda a: a.tick)
    mode_at = {int(a.tick): a.mode for a in acts}
    steps = [a for a in acts if a.mode.startswith("task:L")]
    n_layers = max((len(a.layers) for a in steps), default=0)
    ticks = np.array([int(a.tick) for a in steps], dtype=np.int64)
    chosen = np.array(
        [
            int(a.mode.removeprefix("task:L")) if a.mode.removeprefix("task:L").isdigit() else -1
            for a in steps
        ],
        dtype=np.int64,
    )
    layers = []
    for lv in range(n_layers):
        width = max(
            (len(a.layers[lv].goal_activation) for a in steps if lv < len(a.layers)), default=0
        )
        G = np.full((len(steps), width), np.nan)
        for n, a in enumerate(steps):
            if lv < len(a.layers) and len(a.layers[lv].goal_activation) == width:
                G[n] = list(a.layers[lv].goal_activation)
        active = np.array([a.layers[lv].active_module if lv < len(a.layers) else -1 for a in steps])
        target = np.array([a.layers[lv].target_module if lv < len(a.layers) else -1 for a in steps])
        q = np.array([a.layers[lv].q_active if lv < len(a.layers) else math.nan for a in steps])
        layers.append({"G": G, "active": active, "target": target, "q": q})
    return {
        "ticks": ticks,
        "chosen": chosen,
        "layers": layers,
        "events": events,
        "poses": poses,
        "modes": [a.mode for a in acts],
        "mode_at": mode_at,
    }


# -- numbers ---------------------------------------------------------------------------------
def _segments(ticks: np.ndarray, values: np.ndarray) -> list[list[int]]:
    """Runs of equal value: [first tick, last tick, value]."""
    out: list[list[int]] = []
    for t, v in zip(ticks.tolist(), values.tolist(), strict=True):
        if out and out[-1][2] == v:
            out[-1][1] = t
        else:
            out.append([t, t, v])
    return out


def summarize(out: str | Path) -> dict[str, Any]:
    """The report's numbers, recomputed from the run's logs (and ``run.json``)."""
    outd = Path(out)
    run = json.loads((outd / "run.json").read_text())
    period = float(run["config"]["hal"]["period_s"])
    builds: dict[int, dict[str, Any]] = {}
    replayed: dict[int, int] = {}
    kinds: dict[int, dict[str, int]] = {}
    for pr in run["phases"]:
        if not pr["name"].startswith("build"):
            continue
        evs = read_events(outd / pr["log"])
        rebuilt = {e["layer"] for e in evs if e["kind"] == "layer_built"}
        for lv in rebuilt:  # a layer built again (layer 0 after its refine pass) starts anew
            replayed.pop(lv, None)
            kinds.pop(lv, None)
        for e in evs:
            lv = e["layer"]
            if e["kind"] in ("add", "move", "delete"):
                kinds.setdefault(lv, {"add": 0, "move": 0, "delete": 0})[e["kind"]] += 1
                replayed[lv] = replayed.get(lv, 0) + {"add": 1, "delete": -1, "move": 0}[e["kind"]]
            elif e["kind"] == "layer_built":
                builds[lv] = e["detail"]
    levels = sorted(builds)
    counts = [int(builds[lv]["n_modules"]) for lv in levels]
    goals0 = builds[0]["goals"] if 0 in builds else []
    n_cell = int(run["config"].get("learning", {}).get("bottom", {}).get("grid_n", 9)) ** 2
    summary: dict[str, Any] = {
        "seed": run["seed"],
        "budget": run["budget"]["name"],
        "layers": len(counts),
        "modules_per_layer": counts,
        "modules_from_events": [replayed.get(lv, 0) for lv in levels],
        "events_per_layer": [kinds.get(lv, {"add": 0, "move": 0, "delete": 0}) for lv in levels],
        "bottom_goals_wide": int(sum(1 for g in goals0 if g < n_cell)),
        "bottom_goals_omni": int(sum(1 for g in goals0 if g >= n_cell)),
        "settled": [bool(builds[lv]["settled"]) for lv in levels],
        "passes": [int(builds[lv]["passes"]) for lv in levels],
        "data_s": [float(builds[lv]["data_s"]) for lv in levels],
        "n_transitions": [int(builds[lv]["n_transitions"]) for lv in levels],
        "build_wall_s": [float(builds[lv]["build_wall_s"]) for lv in levels],
        "one_at_top": bool(counts and counts[-1] == 1),
        "falling": bool(all(a > b for a, b in zip(counts, counts[1:], strict=False))),
    }
    explore_outcomes = {}
    for pr in run["phases"]:
        if pr["name"].startswith("explore") and pr["name"] != "explore0":
            for e in read_events(outd / pr["log"]):
                if e["kind"] == "phase_end":
                    explore_outcomes[pr["name"]] = {
                        "transitions": e["detail"].get("transitions"),
                        "outcomes": e["detail"].get("outcomes"),
                    }
    summary["upper_exploration"] = explore_outcomes
    task_phase = next((p for p in run["phases"] if p["name"] == "task"), None)
    if task_phase is not None:
        t = read_task(outd / task_phase["log"])
        placed = next((e for e in t["events"] if e["kind"] == "placed"), None)
        reached = next((e for e in t["events"] if e["kind"] == "reached"), None)
        start_tick = placed["detail"]["tick"] if placed else 0
        segs = _segments(t["ticks"], t["chosen"])
        max_level = int(t["chosen"].max()) if t["chosen"].size else -1
        first_max = int(np.argmax(t["chosen"] == max_level)) if t["chosen"].size else 0
        came_down = bool(
            t["chosen"].size and max_level > 0 and (t["chosen"][first_max:] < max_level).any()
        )
        at_node = next((e for e in t["events"] if e["kind"] == "at_target_node"), None)
        held = next((e for e in t["events"] if e["kind"] == "held"), None)
        task_start = next((e for e in t["events"] if e["kind"] == "task_start"), None)
        # the whole phase, the hold after the reach included
        end_tick = max(t["poses"], default=0)
        end_pose = t["poses"].get(end_tick)
        reach_pose = t["poses"].get(reached["tick"]) if reached else None
        tgt = next(
            (x for x in json.loads((outd / "targets.json").read_text()) if x["name"] == "front"),
            None,
        )
        tp = tgt.get("pose") if tgt else None
        goal = run.get("goal_xy")

        def from_target(p: Any) -> float | None:
            return math.hypot(p[0] - tp[0], p[1] - tp[1]) if p is not None and tp else None

        def goal_error(p: Any) -> float | None:
            if p is None or not tp or not goal:
                return None
            return abs(
                math.hypot(p[0] - goal[0], p[1] - goal[1])
                - math.hypot(tp[0] - goal[0], tp[1] - goal[1])
            )

        hold_ticks = sum(1 for k, m in t["mode_at"].items() if m == "task:hold" and k >= start_tick)
        first_q = [float(L["q"][0]) if L["q"].size else math.nan for L in t["layers"]]
        seconds_per_level = {
            str(lv): round(int((t["chosen"] == lv).sum()) * period, 3)
            for lv in sorted(set(t["chosen"].tolist()))
        }
        seconds_per_level["hold"] = round(hold_ticks * period, 3)
        summary["task"] = {
            "at_target_node_s": (at_node["tick"] - start_tick) * period if at_node else None,
            "end_pose": list(end_pose) if end_pose is not None else None,
            "end_distance_to_target_pose_m": from_target(end_pose),
            "reach_pose": list(reach_pose) if reach_pose is not None else None,
            "reach_distance_to_target_pose_m": from_target(reach_pose),
            "end_goal_distance_error_m": goal_error(end_pose),
            "theta_q": task_start["detail"]["theta_q"] if task_start else None,
            "candidate_q_at_start": first_q,
            "start_pose": run["task_start"],
            "start_tick": int(start_tick),
            "reached": reached is not None,
            "time_s": (reached["tick"] - start_tick) * period if reached else None,
            "held": held is not None,
            # a log from before holding existed: the one-tick test was the whole task
            "hold_s": held["detail"]["hold_s"]
            if held
            else float(run["config"].get("task", {}).get("hold_s", 0.0)),
            "held_at_s": (held["tick"] - start_tick) * period if held else None,
            "end_s": (end_tick - start_tick) * period,
            "steps": int(t["ticks"].size),
            "max_level": max_level,
            "climbed": max_level > 0,
            "came_down": came_down,
            "final_level": int(t["chosen"][-1]) if t["chosen"].size else -1,
            "level_segments": [
                [(a - start_tick) * period, (b - start_tick) * period, v] for a, b, v in segs
            ],
            "ticks_per_level": {
                str(lv): int((t["chosen"] == lv).sum()) for lv in sorted(set(t["chosen"].tolist()))
            },
            "seconds_per_level": seconds_per_level,
            "layer_switches": max(len(segs) - 1, 0),
        }
    summary["phases"] = run["phases"]
    summary["wall_s"] = run["wall_s"]
    return summary


# -- the report --------------------------------------------------------------------------
def make_report(out: str | Path) -> Path:
    """Write ``report.json``, the figures and ``report.md`` into ``out``; returns report.md."""
    outd = Path(out)
    run = json.loads((outd / "run.json").read_text())
    period = float(run["config"]["hal"]["period_s"])
    summ = summarize(outd)
    (outd / "report.json").write_text(json.dumps(summ, indent=2, default=float))
    builds_by: dict[int, dict[str, Any]] = {}
    for pr in run["phases"]:
        if pr["name"].startswith("build"):
            for e in read_events(outd / pr["log"]):
                if e["kind"] == "layer_built":
                    builds_by[e["layer"]] = e["detail"]
    builds = [builds_by[k] for k in sorted(builds_by)]
    targets = json.loads((outd / "targets.json").read_text())
    lcfg = run["config"].get("learning", {})
    grid_n = int(lcfg.get("bottom", {}).get("grid_n", 9))
    cams = list(lcfg.get("bottom", {}).get("cameras", ["wide", "omni"]))
    task_phase = next((p for p in run["phases"] if p["name"] == "task"), None)
    if builds:
        fig_hierarchy(builds, outd / "demo_hierarchy.png")
        fig_bottom_goals(
            builds[0]["goals"],
            grid_n,
            cams,
            targets,
            outd / "demo_bottom_goals.png",
            ids=builds[0]["ids"],
            frames=task_frames(outd, run, summ, cams),
            period_s=period,
            positions=bottom_config(run["config"]).positions(),
        )
        fig_counts(builds, outd / "demo_counts.png")
    task = None
    if task_phase is not None:
        task = read_task(outd / task_phase["log"])
        ids = [b["ids"] for b in builds]
        t0 = summ["task"]["start_tick"]
        reached = next((e["tick"] for e in task["events"] if e["kind"] == "reached"), None)
        if task["ticks"].size:
            fig_activations(task, ids, t0, period, outd / "demo_activations.png")
            fig_climb(task, ids, t0, period, outd / "demo_climb.png")
        fig_path(
            task,
            t0,
            field_geometry(run["config"]),
            targets,
            run["task_start"],
            reached,
            outd / "demo_path.png",
            held=next((e["tick"] for e in task["events"] if e["kind"] == "held"), None),
        )
    md = outd / "report.md"
    md.write_text(_markdown(summ, run, builds))
    return md


def _markdown(s: dict[str, Any], run: dict[str, Any], builds: list[dict[str, Any]]) -> str:
    lines = [f"# Strata demo: seed {s['seed']}, budget {s['budget']}", ""]
    lines += [
        "Every number below is recomputed from this directory's MCAP logs (`report.json`); "
        "the figures are drawn from the same data.",
        "",
    ]
    lines += [
        "## The hierarchy (paper fig. 6)",
        "",
        "![hierarchy](demo_hierarchy.png)",
        "",
        "| layer | modules | add / move / delete | passes | settled | data (robot min) | transitions | build wall (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for lv, n in enumerate(s["modules_per_layer"]):
        k = s["events_per_layer"][lv]
        lines.append(
            f"| {lv} | {n} | {k['add']} / {k['move']} / {k['delete']} | {s['passes'][lv]} | "
            f"{s['settled'][lv]} | {s['data_s'][lv] / 60:.1f} | {s['n_transitions'][lv]} | "
            f"{s['build_wall_s'][lv]:.1f} |"
        )
    lines += [
        "",
        f"- layers: **{s['layers']}**; one module at the top: **{s['one_at_top']}**; "
        f"counts falling layer by layer: **{s['falling']}**",
        f"- bottom goals: {s['bottom_goals_wide']} on the wide camera, {s['bottom_goals_omni']} on the omni",
        "",
        "![bottom goals](demo_bottom_goals.png)",
        "",
        "## How the module counts evolved during exploration",
        "",
        "![counts](demo_counts.png)",
        "",
    ]
    if s.get("upper_exploration"):
        lines += [
            "Upper-layer exploration (random activation of settled lower modules): outcomes of its steps",
            "",
        ]
        for name, d in s["upper_exploration"].items():
            lines.append(f"- {name}: {d['transitions']} transitions, {d['outcomes']}")
        lines.append("")
    t = s.get("task")
    if t:
        lines += [
            '## The task (paper 3.2): start far from the goal facing away, target "front"',
            "",
            f"- start pose (x, y, yaw): {', '.join(f'{v:.2f}' for v in t['start_pose'])}",
            f"- reached and held {t['hold_s']:g} s (every camera within half a grid cell of "
            f"the target state without a break, `controller.hold`): **{t.get('held')}**"
            + (f", the hold complete at {t['held_at_s']:.1f} s" if t.get("held") else ""),
            f"- reached on one tick (the old test, `controller.task.reached`): **{t['reached']}**"
            + (f" in {t['time_s']:.1f} s" if t["reached"] else " within the phase")
            + (
                f", {t['reach_distance_to_target_pose_m']:.2f} m from the target pose then"
                if t.get("reach_distance_to_target_pose_m") is not None
                else ""
            ),
            "- the strategy's own test (a nearest node in common with the target state) first held at "
            + (
                f"{t['at_target_node_s']:.1f} s" if t["at_target_node_s"] is not None else "no time"
            ),
            f"- robot at the end of the phase ({t.get('end_s', 0):.1f} s): "
            + (", ".join(f"{v:.2f}" for v in t["end_pose"]) if t["end_pose"] else "?")
            + (
                f", {t['end_distance_to_target_pose_m']:.2f} m from the target pose"
                if t["end_distance_to_target_pose_m"] is not None
                else ""
            )
            + (
                f"; its distance from the goal's centre {t['end_goal_distance_error_m']:.2f} m "
                "off the target pose's (ground truth)"
                if t.get("end_goal_distance_error_m") is not None
                else ""
            ),
            f"- each layer's candidate max Q at the start (theta_Q {t['theta_q']}): "
            + ", ".join(f"L{lv} {q:.3f}" for lv, q in enumerate(t["candidate_q_at_start"])),
            f"- highest layer used: **{t['max_level']}**; climbed above the bottom: **{t['climbed']}**; "
            f"came back down: **{t['came_down']}**; last layer used: {t['final_level']}",
            f"- control steps per chosen layer: {t['ticks_per_level']}; seconds each layer "
            f"held control (hold: the hold law after the reach): {t.get('seconds_per_level')}; "
            f"layer switches: {t.get('layer_switches')}",
            "",
            "Chosen layer over time (start s, end s, layer):",
            "",
        ]
        for a, b, v in t["level_segments"][:40]:
            lines.append(f"- {a:.2f} - {b:.2f} s: layer {v}")
        if len(t["level_segments"]) > 40:
            lines.append(f"- ... ({len(t['level_segments'])} segments in all, see report.json)")
        lines += [
            "",
            "![climb](demo_climb.png)",
            "",
            "![activations](demo_activations.png)",
            "",
            "![path](demo_path.png)",
            "",
        ]
    lines += [
        "## Phases",
        "",
        "| phase | robot s | wall s | ticks | ticks/s | log |",
        "|---|---|---|---|---|---|",
    ]
    for p in s["phases"]:
        lines.append(
            f"| {p['name']} | {p['robot_s']:g} | {p['wall_s']:.1f} | {p['ticks']} | "
            f"{'-' if not math.isfinite(p['ticks_per_s']) else format(p['ticks_per_s'], '.0f')} | "
            f"{p['log']} |"
        )
    lines += [
        "",
        f"Total wall time: {s['wall_s']:.0f} s.",
        "",
        "## Parameters",
        "",
        f"Seed {s['seed']} (phase k runs with seed {s['seed']} * 100 + k); budget `{s['budget']}`:",
        "",
        "```json",
        json.dumps(run["budget"], indent=1),
        "```",
        "",
        "Learner settings (the defaults of `controller.learning.LearningConfig`, overridden by these):",
        "",
        "```json",
        json.dumps(run["config"].get("learning", {}), indent=1),
        "```",
        "",
        "The whole merged configuration is in `run.json` and in every log's metadata.",
        "",
    ]
    return "\n".join(lines)
