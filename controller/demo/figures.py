"""The figures of the demo's report (:mod:`controller.demo.report` reads the logs and
names the files): one ``fig_*(..., path)`` per PNG, drawn with matplotlib's Agg backend.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from controller.field import FieldGeometry, draw_field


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
    geo: FieldGeometry | None,
    targets: list[dict[str, Any]],
    start: list[float],
    reached_tick: int | None,
    path: Path,
) -> None:
    """The task's path on the field (``geo``: the run's world; None: without the field)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 5.6))
    if geo is not None:
        draw_field(ax, geo)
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
    ax.set_xlabel("x (m), towards the goal")
    ax.set_ylabel("y (m)")
    ax.set_title("The task: the robot's path on the field")
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
