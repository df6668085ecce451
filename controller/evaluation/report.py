"""The evaluation's outputs: ``evaluation.json``, a markdown table and PNG figures."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from controller.evaluation.stats import rate_text, wilson
from controller.field import FieldGeometry, draw_field

log = logging.getLogger(__name__)

LABELS = {"layered": "layered", "bottom": "bottom layer only", "flat": "flat Q (this target)"}


def _fmt_s(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"


def _fmt_m(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def unvisited_line(name: str, info: dict[str, Any]) -> str | None:
    """One line for a target whose state the exploration never saw (None if it did)."""
    if info.get("visited_transitions", 1):
        return None
    near = info.get("nearest_visited")
    where = (
        f"the nearest visited state is nodes {near['nodes']} ({near['transitions']} "
        f"transitions end there, {near['steps']:g} grid step{'' if near['steps'] == 1 else 's'} away)"
        if near
        else "no visited state sees the goal in the same cameras"
    )
    return (
        f"target {name!r} (nodes {info['nodes']}): the exploration never visited this state "
        f"(no bottom transition ends with these nodes together); {where}. Its rates are of "
        "a state the hierarchy has no data for: record a target there, or explore more."
    )


def table_markdown(doc: dict[str, Any]) -> str:
    """The result table: one row per (target, strategy); rates from the per-start
    results. Success is reached and held (``hold_s``); the old one-tick rate beside it."""
    s = doc["settings"]
    hold_s = s.get("hold_s", 0.0)
    lines = [
        f"Starts: {s['starts']} far, facing-away starts (>= {s['min_distance_m']:g} m from the goal), "
        f"seed {s['seed']}, at most {s['max_s']:g} s each; theta_Q {s['theta_q']:g}; "
        f"hierarchy {doc['hierarchy']['module_counts']} modules per layer. Success: reached "
        f"and held {hold_s:g} s (hold law `{s.get('hold', '-')}`); one tick: the old test, "
        "one observation within the tolerance.",
        "",
        "| target | strategy | held | reached and held (Wilson 95 %) | one tick (Wilson 95 %) "
        "| time to reach, median (s) | time held, median (s) | goal distance error, median / max (m), "
        "held within 0.3 m "
        "| control per layer, mean (s) | layer switches, median |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in doc["runs"]:
        lt = run.get("level_time_mean_s") or {}
        lines.append(
            f"| {run['target']} | {LABELS.get(run['strategy'], run['strategy'])} | "
            f"{run['successes']}/{run['n']} | {rate_text(run['successes'], run['n'])} | "
            f"{rate_text(run.get('reached', run['successes']), run['n'])} | "
            f"{_fmt_s(run['time_median_s'])} | {_fmt_s(run.get('held_s_median'))} | "
            f"{_fmt_m(run.get('goal_distance_error_median_m'))} / "
            f"{_fmt_m(run.get('goal_distance_error_max_m'))}, "
            f"{run.get('within_0_3_m', '-')}/{run['successes']} | "
            + (", ".join(f"{'L' + k if k.isdigit() else k} {v:.1f}" for k, v in lt.items()) or "-")
            + f" | {run.get('switches_median', '-')} |"
        )
    unvisited = [unvisited_line(t, info) for t, info in doc.get("target_nodes", {}).items()]
    lines += ["", *(f"**Not visited:** {u}" for u in unvisited if u)] if any(unvisited) else []
    lines += [
        "",
        "Goal distance error: at the end of each held episode, |the robot's distance from the "
        "goal's centre - the target pose's| (ground truth); time held: the longest unbroken "
        "span within the tolerance of the episodes that reached (the episode ends once it "
        "reaches hold_s).",
    ]
    pairs = paired(doc)
    if pairs:
        lines += [
            "",
            "Layered against bottom layer only, start by start (time to the end of the hold "
            "over the starts both held):",
            "",
            "| target | both held | layered faster | slower | same | mean difference (s) "
            "| only layered held | only bottom only |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for t, p in pairs.items():
            diff = "-" if p["mean_diff_s"] is None else f"{p['mean_diff_s']:+.2f}"
            lines.append(
                f"| {t} | {p['both']} | {p['faster']} | {p['slower']} | {p['same']} | {diff} | "
                f"{p['only_layered']} | {p['only_bottom']} |"
            )
    return "\n".join(lines) + "\n"


def paired(doc: dict[str, Any], a: str = "layered", b: str = "bottom") -> dict[str, dict[str, Any]]:
    """Per target run with both strategies ``a`` and ``b``: their episodes from the same
    start compared (``a`` faster / slower / same where both reached; reached by one only)."""
    runs = {(r["target"], r["strategy"]): r["results"] for r in doc["runs"]}
    out: dict[str, dict[str, Any]] = {}
    for (t, strat), ra in runs.items():
        if strat != a or (t, b) not in runs:
            continue
        pairs = list(zip(ra, runs[(t, b)], strict=True))
        d = [x["time_s"] - y["time_s"] for x, y in pairs if x["success"] and y["success"]]
        out[t] = {
            "both": len(d),
            "faster": sum(x < -1e-9 for x in d),
            "slower": sum(x > 1e-9 for x in d),
            "same": sum(abs(x) <= 1e-9 for x in d),
            "mean_diff_s": float(np.mean(d)) if d else None,
            "only_layered": sum(x["success"] and not y["success"] for x, y in pairs),
            "only_bottom": sum(y["success"] and not x["success"] for x, y in pairs),
        }
    return out


def write_json(doc: dict[str, Any], out: Path) -> Path:
    p = out / "evaluation.json"
    p.write_text(json.dumps(doc, indent=1, sort_keys=True))
    return p


def _name(r: dict[str, Any]) -> str:
    return f"{r['target']}: {LABELS.get(r['strategy'], r['strategy'])}"


def _colour(strategy: str) -> str:
    return {"layered": "C0", "bottom": "C1"}.get(strategy, "C2")


def fig_success(doc: dict[str, Any]) -> Any:
    """Success rate per (target, strategy) as horizontal bars (their labels one per row,
    never overlapping), each with its Wilson 95 % interval and ``k/n``."""
    from matplotlib.figure import Figure

    runs = doc["runs"]
    fig = Figure(figsize=(7.5, 1.2 + 0.45 * len(runs)), layout="constrained")
    ax = fig.subplots()
    y = np.arange(len(runs))[::-1]
    rates = [100 * r["successes"] / r["n"] if r["n"] else 0.0 for r in runs]
    ci = [wilson(r["successes"], r["n"]) for r in runs]
    err = np.array(
        [[rt - 100 * lo, 100 * hi - rt] for rt, (lo, hi) in zip(rates, ci, strict=True)]
    ).T
    ax.barh(
        y,
        rates,
        color=[_colour(r["strategy"]) for r in runs],
        xerr=err.reshape(2, -1),
        capsize=3,
        ecolor="k",
    )
    for yy, r, (lo, hi) in zip(y, runs, ci, strict=True):
        ax.text(
            101,
            yy,
            f"{r['successes']}/{r['n']}  [{100 * lo:.0f}, {100 * hi:.0f}] %",
            va="center",
            fontsize=8,
        )
    ax.set_yticks(y, [_name(r) for r in runs], fontsize=8)
    ax.set_xlabel("success rate (%), bars: Wilson 95 % interval")
    ax.set_xlim(0, 135)
    ax.set_xticks(range(0, 101, 20))
    ax.set_title(f"{doc['settings']['starts']} far, facing-away starts", fontsize=10)
    return fig


def _target_axes(ax: Any, doc: dict[str, Any], run: dict[str, Any], star: str, key: str) -> None:
    """A path figure's target star, axis labels and title (successes are held ones)."""
    tp = doc["targets"][run["target"]]["pose"]
    ax.plot(tp[0], tp[1], star, ms=10)
    ax.set_xlabel("x (m), towards the goal")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"{LABELS.get(run['strategy'], run['strategy'])}: {run['successes']}/{run['n']} "
        f"held\n({key})",
        fontsize=8,
    )


def fig_paths(doc: dict[str, Any]) -> Any | None:
    """The first six episodes' paths per strategy on the main target (dotted: failed)."""
    from matplotlib.figure import Figure

    w = doc["world"]
    geo = FieldGeometry(*w["field_m"], w["goal_width_m"], tuple(w["goal_xy"]))
    front = [r for r in doc["runs"] if r["target"] == doc["settings"]["main_target"]]
    if not front:
        return None
    fig = Figure(figsize=(4.4 * len(front), 3.8), layout="constrained")
    axes = fig.subplots(1, len(front), squeeze=False)
    for ax, run in zip(axes[0], front, strict=True):
        draw_field(ax, geo, goal_lw=5.0, labels=False)
        for k, res in enumerate(run["results"][:6]):
            xy = res["path"]
            if not xy:
                continue
            xs, ys = zip(*xy, strict=True)
            ax.plot(xs, ys, lw=1, color=f"C{k}", ls="-" if res["success"] else ":")
            ax.plot(xs[0], ys[0], "o", color=f"C{k}", ms=4)
            ax.plot(xs[-1], ys[-1], "x", color=f"C{k}", ms=5)
            ax.arrow(
                xs[0],
                ys[0],
                0.4 * math.cos(res["start"][2]),
                0.4 * math.sin(res["start"][2]),
                color=f"C{k}",
                head_width=0.12,
            )
        _target_axes(ax, doc, run, "k*", "o start, x end, dotted: failed, star: target")
    return fig


def layer_colour(level: int) -> str:
    """The colour of a layer in control in every path figure (hold law: black)."""
    return "k" if level == -2 else "0.6" if level < 0 else f"C{level}"


def layer_name(level: int) -> str:
    return "hold law" if level == -2 else "no decision" if level < 0 else f"layer {level}"


def path_levels(res: dict[str, Any], period_s: float, every: int) -> list[int]:
    """The mode in control (layer, -1 none, -2 hold law) at each kept path point."""
    sp = res.get("level_spans") or []
    out = []
    for i in range(len(res["path"])):
        t = min(i * every, max(res["ticks"], 0)) * period_s
        lv = next((int(m) for a, b, m in sp if a - 1e-9 <= t < b - 1e-9), sp[-1][2] if sp else -1)
        out.append(int(lv))
    return out


def fig_layers(doc: dict[str, Any]) -> Any | None:
    """The main target's first six layered episodes on the field, each path coloured by
    the layer in control (black: the hold law after the reach), to the episode's end."""
    from matplotlib.figure import Figure

    from controller.evaluation.runner import PATH_EVERY

    w = doc["world"]
    geo = FieldGeometry(*w["field_m"], w["goal_width_m"], tuple(w["goal_xy"]))
    runs = [r for r in doc["runs"] if r["target"] == doc["settings"]["main_target"]]
    if not runs:
        return None
    period = float(doc["settings"].get("period_s", 1 / 30))
    fig = Figure(figsize=(4.4 * len(runs), 4.2), layout="constrained")
    axes = fig.subplots(1, len(runs), squeeze=False)
    seen: dict[int, Any] = {}
    for ax, run in zip(axes[0], runs, strict=True):
        draw_field(ax, geo, goal_lw=5.0, labels=False)
        for res in run["results"][:6]:
            xy = np.asarray(res["path"], dtype=float).reshape(-1, 2)
            if not len(xy):
                continue
            lv = path_levels(res, period, PATH_EVERY)
            for k in range(len(xy) - 1):
                (ln,) = ax.plot(
                    xy[k : k + 2, 0], xy[k : k + 2, 1], lw=1.4, color=layer_colour(lv[k])
                )
                seen.setdefault(lv[k], ln)
            ax.plot(xy[0, 0], xy[0, 1], "o", color="g", ms=4)
            ax.plot(xy[-1, 0], xy[-1, 1], "x", color="k" if res["success"] else "r", ms=6)
        _target_axes(ax, doc, run, "r*", "o start, x end: black held, red not")
    keys = sorted(seen, key=lambda v: (v < 0, v))
    fig.legend(
        [seen[k] for k in keys],
        [layer_name(k) for k in keys],
        loc="outside lower center",
        ncols=min(len(keys), 6),
        fontsize=8,
    )
    return fig


def fig_times(doc: dict[str, Any]) -> Any:
    """Time to target of the successes per (target, strategy), horizontal boxes."""
    from matplotlib.figure import Figure

    runs = doc["runs"]
    fig = Figure(figsize=(7.5, 1.2 + 0.45 * len(runs)), layout="constrained")
    ax = fig.subplots()
    data = [[res["time_s"] for res in r["results"] if res["success"]] for r in runs]
    y = np.arange(len(runs))[::-1] + 1
    import matplotlib

    # horizontal boxes: ``orientation`` since matplotlib 3.10 (``vert`` deprecated in 3.11)
    major, minor = (int(x) for x in matplotlib.__version__.split(".")[:2])
    flip = {"orientation": "horizontal"} if (major, minor) >= (3, 10) else {"vert": False}
    ax.boxplot([d if d else [math.nan] for d in data], positions=y, showfliers=True, **flip)
    for yy, d in zip(y, data, strict=True):
        ax.plot(
            d,
            np.full(len(d), yy) + np.linspace(-0.15, 0.15, len(d)),
            ".",
            ms=3,
            color="k",
            alpha=0.5,
        )
    ax.set_yticks(
        y, [f"{_name(r)} ({len(d)})" for r, d in zip(runs, data, strict=True)], fontsize=8
    )
    ax.set_xlabel("time to target (s), successes only (their number in brackets)")
    return fig


def fig_distance(doc: dict[str, Any]) -> Any | None:
    """Success rate against start distance on the main target, four distance bins,
    each rate with its Wilson 95 % interval."""
    from matplotlib.figure import Figure

    front = [r for r in doc["runs"] if r["target"] == doc["settings"]["main_target"]]
    if not front:
        return None
    fig = Figure(figsize=(5.5, 3.8), layout="constrained")
    ax = fig.subplots()
    dists = [res["distance_m"] for res in front[0]["results"]]
    edges = np.linspace(min(dists), max(dists) + 1e-9, 5)
    for j, run in enumerate(front):
        d = np.array([res["distance_m"] for res in run["results"]])
        ok = np.array([res["success"] for res in run["results"]], dtype=bool)
        mids, rates, lo, hi = [], [], [], []
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            sel = (d >= a) & (d < b)
            if sel.any():
                k, n = int(ok[sel].sum()), int(sel.sum())
                w0, w1 = wilson(k, n)
                # strategies side by side in a bin, so their intervals do not hide each other
                mids.append((a + b) / 2 + (j - (len(front) - 1) / 2) * 0.08 * (b - a))
                rates.append(100 * k / n)
                lo.append(100 * k / n - 100 * w0)
                hi.append(100 * w1 - 100 * k / n)
        ax.errorbar(
            mids,
            rates,
            yerr=[lo, hi],
            fmt="o-",
            capsize=3,
            label=LABELS.get(run["strategy"], run["strategy"]),
        )
    ax.set_xlabel("start distance to the goal (m)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-5, 105)
    ax.set_title("bars: Wilson 95 % interval of each bin's rate", fontsize=9)
    ax.legend(fontsize=8)
    return fig


def write_figures(doc: dict[str, Any], out: Path, prefix: str = "eval_") -> list[Path]:
    """Success bars, paths of a few runs on the field (and coloured by the layer in
    control), time distributions, success vs distance (PNG, Agg): ``fig_success``,
    ``fig_paths``, ``fig_layers``, ``fig_times``, ``fig_distance``."""
    import matplotlib

    matplotlib.use("Agg")
    paths: list[Path] = []
    for name, make in (
        ("success", fig_success),
        ("paths", fig_paths),
        ("layers", fig_layers),
        ("times", fig_times),
        ("distance", fig_distance),
    ):
        fig = make(doc)
        if fig is not None:
            paths.append(out / f"{prefix}{name}.png")
            fig.savefig(paths[-1], dpi=110)
    return paths
