"""The figures of the demo's report (:mod:`controller.demo.report` reads the logs and
names the files): one ``fig_*(..., path)`` per PNG, drawn with matplotlib's Agg backend.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from controller.demo.goals_figure import fig_bottom_goals, place_labels
from controller.field import FieldGeometry, draw_field

__all__ = [
    "fig_activations",
    "fig_bottom_goals",
    "fig_climb",
    "fig_counts",
    "fig_hierarchy",
    "fig_path",
    "place_labels",
]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_hierarchy(builds: list[dict[str, Any]], path: Path) -> Any:
    """Modules per layer, each labelled with its id (the ids the goals figure, the
    task's activations and the logs' events use), each upper module linked to the
    lower module that is its goal. Returns the figure."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 1.5 + 1.2 * len(builds)))
    xs: list[np.ndarray] = []
    for lv, b in enumerate(builds):
        n = b["n_modules"]
        ids = list(b.get("ids") or range(n))
        x = np.linspace(0, 1, n + 2)[1:-1] if n else np.zeros(0)
        xs.append(x)
        ax.scatter(x, np.full(n, lv), s=max(8, 200 / max(n, 1) ** 0.5), zorder=3)
        for xm, mid in zip(x, ids, strict=False):
            ax.text(
                xm,
                lv + 0.12,
                str(mid),
                ha="center",
                va="bottom",
                fontsize=5 if n > 30 else 7,
                rotation=90 if n > 30 else 0,
            )
        ax.text(1.02, lv, f"layer {lv}: {n}", va="center")
    for lv in range(1, len(builds)):
        for m, g in enumerate(builds[lv]["goals"]):
            if g < len(xs[lv - 1]):
                ax.plot([xs[lv][m], xs[lv - 1][g]], [lv, lv - 1], color="0.6", lw=0.7, zorder=1)
    ax.set_yticks(range(len(builds)))
    ax.set_ylim(-0.4, len(builds) - 0.3)
    ax.set_ylabel("layer")
    ax.set_xticks([])
    ax.set_xlim(-0.02, 1.25)
    ax.set_title(
        "The hierarchy: modules per layer, numbered by id "
        "(lines: an upper module's goal is a lower module)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


def fig_counts(builds: list[dict[str, Any]], path: Path) -> Any:
    """Module count per layer as self-distribution swept its data, on a linear axis,
    each layer's final count written at its line's end. Returns the figure."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.4))
    for lv, b in enumerate(builds):
        t = np.asarray(b["count_times_s"], dtype=float) / 60.0
        (line,) = ax.step(
            t,
            b["counts"],
            where="post",
            label=f"layer {lv} ({b['n_modules']} at the end, "
            f"{b['passes']} pass(es), data {b['data_s'] / 60:.1f} min)",
        )
        if len(t):
            ax.annotate(
                str(b["n_modules"]),
                (t[-1], b["counts"][-1]),
                xytext=(4, 0),
                textcoords="offset points",
                va="center",
                color=line.get_color(),
                fontsize=9,
                fontweight="bold",
            )
    ax.set_xlabel(
        "robot time of the layer's exploration data swept (min; past its length = later passes)"
    )
    ax.set_ylabel("modules")
    ax.set_ylim(bottom=0)
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.grid(alpha=0.3)
    ax.set_title("Module count per layer during self-distribution")
    ax.legend(fontsize=8, loc="lower right")  # late in a sweep the counts are high: room below
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


#: what a gap in the "nearest the target" line means (target_module -1 in the log)
NO_CANDIDATE = "gap: no candidate (the layer not considered that step: target_module -1)"


def fig_activations(
    task: dict[str, Any], ids: list[list[int]], t0: int, period: float, path: Path
) -> Any:
    """Per layer (top first) every module's goal activation over the task (rows by
    module, labelled by id), the active module and the module nearest the target
    marked; one colourbar for g. Returns the figure."""
    plt = _plt()
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    L = task["layers"]
    fig, axes = plt.subplots(
        len(L),
        1,
        figsize=(10, 2.6 + 2.0 * len(L)),
        sharex=True,
        squeeze=False,
        layout="constrained",
    )
    t = (task["ticks"] - t0) * period
    im, gaps = None, False
    for lv, ax in enumerate(axes[::-1, 0]):
        d = L[lv]
        G = d["G"]
        if G.size == 0:
            continue
        ext = [t[0], t[-1] if len(t) > 1 else t[0] + period, G.shape[1] - 0.5, -0.5]
        im = ax.imshow(
            G.T, aspect="auto", extent=ext, cmap="viridis", vmin=0, vmax=1, interpolation="nearest"
        )
        lids = ids[lv] if lv < len(ids) else []
        idx = {mid: i for i, mid in enumerate(lids)}
        act = np.array([idx.get(int(a), np.nan) for a in d["active"]], dtype=float)
        tgt = np.array([idx.get(int(a), np.nan) for a in d["target"]], dtype=float)
        ax.plot(t, act, "o", ms=3.5, mfc="red", mec="white", mew=0.4, label="active module")
        ax.plot(t, tgt, "-", color="white", lw=1.2, label="module nearest the target")
        gaps = gaps or bool(np.isnan(tgt).any())
        ax.yaxis.set_major_locator(MaxNLocator(integer=True, nbins=min(G.shape[1], 8)))
        ax.yaxis.set_major_formatter(
            FuncFormatter(
                lambda v, _p, lids=lids: (
                    str(lids[int(v)]) if 0 <= v < len(lids) and v == int(v) else ""
                )
            )
        )
        ax.set_ylabel(f"layer {lv}\nmodule id")
    axes[-1, 0].set_xlabel("task time (s)")
    handles, labels = axes[-1, 0].get_legend_handles_labels()
    if gaps:
        from matplotlib.lines import Line2D

        handles.append(Line2D([], [], ls="none"))
        labels.append("white line's gaps: " + NO_CANDIDATE.removeprefix("gap: "))
    # one legend under the plots (on the black-bodied figure it hides nothing)
    fig.legend(handles, labels, loc="outside lower center", ncols=3, fontsize=8, facecolor="0.85")
    if im is not None:
        fig.colorbar(im, ax=axes[:, 0].tolist(), label="goal activation g", shrink=0.9)
    fig.suptitle(
        "Goal activations per layer during the task (colour: g; red: the active module; "
        "white: the module nearest the target)",
        fontsize=10,
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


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
    geo: FieldGeometry | None,
    targets: list[dict[str, Any]],
    start: list[float],
    reached_tick: int | None,
    path: Path,
    held: int | None = None,
) -> Any:
    """The task's whole path on the field (``geo``: the run's world; None: without the
    field), to the end of the phase, coloured by the layer the strategy chose at each
    step (black: the hold law, after the reach), with its start, the point the target
    was first reached, where the hold completed (``held``) and its end. Returns the
    figure."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9.5, 5.6))
    if geo is not None:
        draw_field(ax, geo)
    ticks = sorted(k for k in task["poses"] if k >= t0)
    pts = np.array([task["poses"][k][:2] for k in ticks]).reshape(-1, 2)
    # the chosen layer at each pose's tick: the last step at or before it (-1 before any)
    st, ch = np.asarray(task["ticks"]), np.asarray(task["chosen"])
    pos = np.searchsorted(st, np.asarray(ticks), side="right") - 1
    level = np.where(pos >= 0, ch[np.clip(pos, 0, None)] if ch.size else -1, -1)
    modes = task.get("mode_at", {})
    level = np.array(
        [
            -2 if modes.get(k) == "task:hold" else int(lv)
            for k, lv in zip(ticks, level, strict=True)
        ],
        dtype=np.int64,
    )
    names = {-1: "before the first step", -2: "hold law (after the reach)"}
    for lv in sorted(set(level.tolist())) if len(pts) else []:
        # each run of one level drawn with its neighbour point, so the path has no gaps
        sel = level == lv
        seg = np.flatnonzero(sel)
        runs = np.split(seg, np.flatnonzero(np.diff(seg) > 1) + 1)
        colour = "k" if lv == -2 else "0.5" if lv < 0 else f"C{lv}"
        for i, r in enumerate(runs):
            r2 = np.append(r, r[-1] + 1) if r[-1] + 1 < len(pts) else r
            ax.plot(
                pts[r2, 0],
                pts[r2, 1],
                "-",
                lw=1.6,
                color=colour,
                label=(names.get(lv) or f"layer {lv} chosen") if i == 0 else None,
            )
    ax.plot([start[0]], [start[1]], "go", ms=8, label="start", zorder=5)
    ax.arrow(
        start[0],
        start[1],
        0.5 * math.cos(start[2]),
        0.5 * math.sin(start[2]),
        color="g",
        width=0.02,
        zorder=5,
    )
    if reached_tick is not None and reached_tick in task["poses"]:
        rx, ry, _ = task["poses"][reached_tick]
        ax.plot(
            [rx],
            [ry],
            "D",
            ms=8,
            mfc="none",
            mec="k",
            mew=1.5,
            zorder=6,
            label=f"target reached (tick {reached_tick})",
        )
    if held is not None and held in task["poses"]:
        hx, hy, _ = task["poses"][held]
        ax.plot([hx], [hy], "s", ms=8, mfc="none", mec="m", mew=1.5, zorder=6,
                label=f"reached and held (tick {held})")  # fmt: skip
    if len(pts):
        ax.plot(pts[-1, 0], pts[-1, 1], "kX", ms=9, zorder=6, label="end of the phase")
    poses = [(tg["name"], tg["pose"]) for tg in targets if tg.get("pose")]
    spots = place_labels([(p[0], p[1]) for _, p in poses], (0.5, 0.25))
    for (name, (x, y, _yaw)), (lx, ly) in zip(poses, spots, strict=True):
        ax.plot(
            [x],
            [y],
            marker="*",
            ls="none",
            ms=12,
            zorder=4,
            color="red" if name == "front" else "orange",
        )
        ax.annotate(
            name,
            (x, y),
            xytext=(lx, ly),
            fontsize=8,
            arrowprops={"arrowstyle": "-", "color": "0.3", "lw": 0.5},
        )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m), towards the goal")
    ax.set_ylabel("y (m)")
    ax.set_title("The task: the robot's whole path on the field (colour: the layer chosen)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig
