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
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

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
        task_start = next((e for e in t["events"] if e["kind"] == "task_start"), None)
        end_tick = reached["tick"] if reached else max(t["poses"], default=0)
        end_pose = t["poses"].get(end_tick)
        tgt = next(
            (x for x in json.loads((outd / "targets.json").read_text()) if x["name"] == "front"),
            None,
        )
        dist = (
            math.hypot(end_pose[0] - tgt["pose"][0], end_pose[1] - tgt["pose"][1])
            if end_pose is not None and tgt and tgt.get("pose")
            else None
        )
        first_q = [float(L["q"][0]) if L["q"].size else math.nan for L in t["layers"]]
        summary["task"] = {
            "at_target_node_s": (at_node["tick"] - start_tick) * period if at_node else None,
            "end_pose": list(end_pose) if end_pose is not None else None,
            "end_distance_to_target_pose_m": dist,
            "theta_q": task_start["detail"]["theta_q"] if task_start else None,
            "candidate_q_at_start": first_q,
            "start_pose": run["task_start"],
            "start_tick": int(start_tick),
            "reached": reached is not None,
            "time_s": (reached["tick"] - start_tick) * period if reached else None,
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
        }
    summary["phases"] = run["phases"]
    summary["wall_s"] = run["wall_s"]
    return summary


# -- figures -------------------------------------------------------------------------------
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_hierarchy(builds: list[dict[str, Any]], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 1.3 + 1.1 * len(builds)))
    xs: list[np.ndarray] = []
    for lv, b in enumerate(builds):
        n = b["n_modules"]
        x = np.linspace(0, 1, n + 2)[1:-1] if n else np.zeros(0)
        xs.append(x)
        ax.scatter(x, np.full(n, lv), s=max(8, 200 / max(n, 1) ** 0.5), zorder=3)
        ax.text(1.02, lv, f"layer {lv}: {n}", va="center")
    for lv in range(1, len(builds)):
        for m, g in enumerate(builds[lv]["goals"]):
            if g < len(xs[lv - 1]):
                ax.plot([xs[lv][m], xs[lv - 1][g]], [lv, lv - 1], color="0.6", lw=0.7, zorder=1)
    ax.set_yticks(range(len(builds)))
    ax.set_ylabel("layer")
    ax.set_xticks([])
    ax.set_xlim(-0.02, 1.25)
    ax.set_title(
        "The hierarchy: modules per layer (lines: an upper module's goal is a lower module)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_bottom_goals(
    goals: list[int], grid_n: int, cams: list[str], targets: list[dict[str, Any]], path: Path
) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, len(cams), figsize=(5 * len(cams), 4.6))
    axes = np.atleast_1d(axes)
    cell = grid_n * grid_n
    for c, (ax, cam) in enumerate(zip(axes, cams, strict=True)):
        k = np.arange(cell)
        ax.scatter((k % grid_n) / (grid_n - 1), (k // grid_n) / (grid_n - 1), s=6, color="0.75")
        mine = [g - c * cell for g in goals if c * cell <= g < (c + 1) * cell]
        ax.scatter(
            [(g % grid_n) / (grid_n - 1) for g in mine],
            [(g // grid_n) / (grid_n - 1) for g in mine],
            s=70,
            marker="s",
            label=f"bottom module goals ({len(mine)})",
        )
        for t in targets:
            uv = t["features"].get(cam)
            if uv is not None:
                ax.scatter(
                    [uv[0]],
                    [uv[1]],
                    marker="*",
                    s=120,
                    color="red" if t["name"] == "front" else "orange",
                )
                ax.annotate(t["name"], uv, textcoords="offset points", xytext=(4, 4), fontsize=8)
        ax.set_xlim(-0.05, 1.05)
        ax.set_ylim(1.05, -0.05)  # v down, as in the image
        ax.set_aspect("equal")
        ax.set_title(f"{cam} camera image plane (u right, v down)")
        ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_counts(builds: list[dict[str, Any]], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    for lv, b in enumerate(builds):
        t = np.asarray(b["count_times_s"], dtype=float) / 60.0
        ax.step(
            t,
            b["counts"],
            where="post",
            label=f"layer {lv} ({b['n_modules']} at the end, "
            f"{b['passes']} pass(es), data {b['data_s'] / 60:.1f} min)",
        )
    ax.set_xlabel(
        "robot time of the layer's exploration data swept (min; past its length = later passes)"
    )
    ax.set_ylabel("modules")
    ax.set_yscale("symlog", linthresh=5)
    ax.set_title("Module count per layer during self-distribution")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_activations(
    task: dict[str, Any], ids: list[list[int]], t0: int, period: float, path: Path
) -> None:
    plt = _plt()
    L = task["layers"]
    fig, axes = plt.subplots(
        len(L), 1, figsize=(10, 2.2 + 2.0 * len(L)), sharex=True, squeeze=False
    )
    t = (task["ticks"] - t0) * period
    for lv, ax in enumerate(axes[::-1, 0]):
        d = L[lv]
        G = d["G"]
        if G.size == 0:
            continue
        ext = [t[0], t[-1] if len(t) > 1 else t[0] + period, G.shape[1] - 0.5, -0.5]
        ax.imshow(
            G.T, aspect="auto", extent=ext, cmap="viridis", vmin=0, vmax=1, interpolation="nearest"
        )
        idx = {mid: i for i, mid in enumerate(ids[lv])} if lv < len(ids) else {}
        act = np.array([idx.get(int(a), np.nan) for a in d["active"]], dtype=float)
        tgt = np.array([idx.get(int(a), np.nan) for a in d["target"]], dtype=float)
        ax.plot(t, act, "r.", ms=2.5, label="active module")
        ax.plot(t, tgt, "w-", lw=0.8, alpha=0.8, label="module nearest the target")
        ax.set_ylabel(f"layer {lv}\nmodule")
        if lv == len(L) - 1:
            ax.legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel("task time (s)")
    fig.suptitle(
        "Goal activations per layer during the task (colour: g in [0, 1]; red: the active module)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_climb(
    task: dict[str, Any], ids: list[list[int]], t0: int, period: float, path: Path
) -> None:
    """Left: the whole task; right: zoomed on the first layer changes (the climb is short)."""
    plt = _plt()
    L = task["layers"]
    rows = len(L) + 1
    fig, axes = plt.subplots(
        rows,
        2,
        figsize=(12, 2 + 1.3 * rows),
        sharey="row",
        squeeze=False,
        gridspec_kw={"width_ratios": [2, 1]},
    )
    t = (task["ticks"] - t0) * period
    ch = task["chosen"]
    change = np.flatnonzero(np.diff(ch) != 0) if ch.size > 1 else np.zeros(0, dtype=int)
    last = t[change[min(len(change), 6) - 1] + 1] if change.size else (t[-1] if t.size else 1.0)
    zoom = (max(t[0] - period, -period) if t.size else 0.0, max(3.0 * last, 2.0))
    for col in range(2):
        axes[0, col].step(t, ch, where="post", color="k")
        axes[0, col].set_yticks(range(len(L)))
        for lv in range(len(L)):
            ax = axes[len(L) - lv, col]
            idx = {mid: i for i, mid in enumerate(ids[lv])} if lv < len(ids) else {}
            act = np.array([idx.get(int(a), np.nan) for a in L[lv]["active"]], dtype=float)
            ax.plot(t, act, ".", ms=3)
            n = len(ids[lv]) if lv < len(ids) else 1
            ax.set_ylim(-0.5, max(n - 0.5, 0.5))
            if col == 0:
                ax.set_ylabel(f"layer {lv}\nactive")
        axes[-1, col].set_xlabel("task time (s)")
    axes[0, 0].set_ylabel("chosen\nlayer")
    for r in range(rows):
        if t.size:
            axes[r, 0].set_xlim(t[0] - period, t[-1] + period)
        axes[r, 1].set_xlim(*zoom)
    axes[0, 0].set_title(
        "The climb and descent: the chosen layer, each layer's active module (index)"
    )
    axes[0, 1].set_title(f"zoom: first {zoom[1]:.1f} s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_path(
    task: dict[str, Any],
    t0: int,
    field_m: list[float],
    goal_xy: list[float],
    targets: list[dict[str, Any]],
    start: list[float],
    reached_tick: int | None,
    path: Path,
) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 5.6))
    Lf, Wf = field_m
    ax.add_patch(plt.Rectangle((-Lf / 2, -Wf / 2), Lf, Wf, fill=False, lw=1.5))
    ax.plot(
        [goal_xy[0], goal_xy[0]],
        [goal_xy[1] - 1.0, goal_xy[1] + 1.0],
        color="gold",
        lw=6,
        label="goal",
    )
    end = reached_tick if reached_tick is not None else max(task["poses"], default=t0)
    pts = np.array([task["poses"][k][:2] for k in sorted(task["poses"]) if t0 <= k <= end])
    if len(pts):
        ax.plot(pts[:, 0], pts[:, 1], "-", lw=1.2, label="robot path")
    ax.plot([start[0]], [start[1]], "go", label="start")
    ax.arrow(
        start[0],
        start[1],
        0.5 * math.cos(start[2]),
        0.5 * math.sin(start[2]),
        color="g",
        width=0.02,
    )
    for tg in targets:
        if tg.get("pose"):
            x, y, yaw = tg["pose"]
            ax.plot(
                [x],
                [y],
                marker="*",
                ls="none",
                ms=12,
                color="red" if tg["name"] == "front" else "orange",
            )
            ax.annotate(tg["name"], (x, y), textcoords="offset points", xytext=(4, -10), fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlim(-Lf / 2 - 0.2, Lf / 2 + 0.2)
    ax.set_ylim(-Wf / 2 - 0.2, Wf / 2 + 0.2)
    ax.set_xlabel("x (m), towards the goal")
    ax.set_ylabel("y (m)")
    ax.set_title("The task: the robot's path on the field")
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    if builds:
        fig_hierarchy(builds, outd / "demo_hierarchy.png")
        fig_bottom_goals(builds[0]["goals"], grid_n, cams, targets, outd / "demo_bottom_goals.png")
        fig_counts(builds, outd / "demo_counts.png")
    task_phase = next((p for p in run["phases"] if p["name"] == "task"), None)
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
            run["field_m"],
            run["goal_xy"],
            targets,
            run["task_start"],
            reached,
            outd / "demo_path.png",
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
            f"- reached (every camera within half a grid cell of the target state, "
            f"`controller.task.reached`): **{t['reached']}**"
            + (f" in {t['time_s']:.1f} s" if t["reached"] else " within the phase"),
            "- the strategy's own test (a nearest node in common with the target state) first held at "
            + (
                f"{t['at_target_node_s']:.1f} s" if t["at_target_node_s"] is not None else "no time"
            ),
            "- robot at the end: "
            + (", ".join(f"{v:.2f}" for v in t["end_pose"]) if t["end_pose"] else "?")
            + (
                f", {t['end_distance_to_target_pose_m']:.2f} m from the target pose"
                if t["end_distance_to_target_pose_m"] is not None
                else ""
            ),
            f"- each layer's candidate max Q at the start (theta_Q {t['theta_q']}): "
            + ", ".join(f"L{lv} {q:.3f}" for lv, q in enumerate(t["candidate_q_at_start"])),
            f"- highest layer used: **{t['max_level']}**; climbed above the bottom: **{t['climbed']}**; "
            f"came back down: **{t['came_down']}**; last layer used: {t['final_level']}",
            f"- control steps per chosen layer: {t['ticks_per_level']}",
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
            f"{p['ticks_per_s']:.0f} | {p['log']} |"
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
